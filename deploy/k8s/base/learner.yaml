# The learner's stable network name (headless: it resolves to the one pod), for actors and clients.
apiVersion: v1
kind: Service
metadata:
  name: doomfleet-learner
  labels:
    app.kubernetes.io/component: learner
spec:
  clusterIP: None
  selector:
    app.kubernetes.io/component: learner
  ports:
    - {name: control, port: 5555, targetPort: control}
    - {name: experience, port: 5556, targetPort: experience}
    - {name: weights, port: 5557, targetPort: weights}
    - {name: policy, port: 5558, targetPort: policy}
    - {name: metrics, port: 9100, targetPort: metrics}
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: doomfleet-learner
  labels:
    app.kubernetes.io/component: learner
spec:
  serviceName: doomfleet-learner
  replicas: 1  # one learner per run
  selector:
    matchLabels:
      app.kubernetes.io/component: learner
  template:
    metadata:
      labels:
        app.kubernetes.io/component: learner
    spec:
      # longer than a final checkpoint with a replay snapshot: SIGTERM, then this long before SIGKILL
      terminationGracePeriodSeconds: 180
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        fsGroup: 10001
      containers:
        - name: learner
          image: doomfleet
          args:
            - learner
            - --run-dir=/runs/main  # resumed from its volume when rescheduled, started when empty
            - --config=/opt/doomfleet/configs/deathmatch.toml
            - --service.host=0.0.0.0
            - --service.keys=/keys/learner
            - --service.metrics_port=9100
            - --run.torch_threads=2  # its CPU request; actors and the policy service keep 1
          ports:
            - {name: control, containerPort: 5555}
            - {name: experience, containerPort: 5556}
            - {name: weights, containerPort: 5557}
            - {name: policy, containerPort: 5558}
            - {name: metrics, containerPort: 9100}
          readinessProbe:  # bound and serving
            httpGet: {path: /readyz, port: metrics}
            periodSeconds: 10
            failureThreshold: 3
          livenessProbe:  # its loop is turning
            httpGet: {path: /healthz, port: metrics}
            initialDelaySeconds: 120  # resuming a large replay snapshot takes a while
            periodSeconds: 20
            failureThreshold: 6
          resources:
            requests: {cpu: "2", memory: 8Gi}
            limits: {memory: 16Gi}
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: {drop: [ALL]}
          volumeMounts:
            - {name: runs, mountPath: /runs}
            - {name: keys, mountPath: /keys/learner, readOnly: true}
            - {name: shm, mountPath: /dev/shm}
            - {name: work, mountPath: /home/doomfleet/work}
            - {name: tmp, mountPath: /tmp}
      volumes:
        - name: keys  # a folder: learner.key, learner.key_secret, authorized/<peer>.key
          secret:
            secretName: doomfleet-learner-keys
            items:
              - {key: learner.key, path: learner.key}
              - {key: learner.key_secret, path: learner.key_secret}
              - {key: actor1.key, path: authorized/actor1.key}
              - {key: client1.key, path: authorized/client1.key}
        - name: shm
          emptyDir: {medium: Memory, sizeLimit: 1Gi}
        - name: work  # ViZDoom (the evaluations) writes into its working directory
          emptyDir: {}
        - name: tmp
          emptyDir: {}
  volumeClaimTemplates:
    - metadata:
        name: runs
      spec:
        accessModes: [ReadWriteOnce]
        resources:
          requests: {storage: 20Gi}
