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
# One learner per run. It never exits on its own: at the end of its budget it tells the actors
# the run is over (their Job completes) and stays up, ready, its policy service on 5558 answering
# with the final weights (--run.when_done=serve), so the StatefulSet never starts the run again.
# Rescheduled before the end, it resumes the run on its volume, replay memory included.
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: doomfleet-learner
  labels:
    app.kubernetes.io/component: learner
  annotations:  # checkov's checks that these manifests do not follow, each with its reason
    checkov.io/skip1: CKV_K8S_11=no CPU limit on the learner, by choice - CFS throttling stalls every update; its request reserves the cores
    checkov.io/skip2: CKV_K8S_15=IfNotPresent, by choice - an image loaded onto the nodes (kind, k3s) has no registry to pull from
    checkov.io/skip3: CKV_K8S_43=a tag here, the project's version - pin the digest your registry gave in the overlay's images (digest:)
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
      automountServiceAccountToken: false  # it never talks to the API server
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile: {type: RuntimeDefault}
      containers:
        - name: learner
          image: doomfleet
          imagePullPolicy: IfNotPresent
          # what overlays change is in env (patched by name), not in the argument list's positions
          env:
            - {name: DOOMFLEET_CONFIG, value: /opt/doomfleet/configs/deathmatch.toml}
            - {name: DOOMFLEET_TORCH_THREADS, value: "2"}  # its CPU request; actors keep 1
            - {name: DOOMFLEET_DEVICE, value: cpu}
          args:
            - learner
            - --run-dir=/runs/main  # resumed from its volume when rescheduled, started when empty
            - --config=$(DOOMFLEET_CONFIG)
            - --service.host=0.0.0.0
            - --service.keys=/keys/learner
            - --service.authorized=/keys/authorized  # every public key of the Secret, mounted whole
            - --service.metrics_port=9100
            - --run.torch_threads=$(DOOMFLEET_TORCH_THREADS)
            - --run.device=$(DOOMFLEET_DEVICE)
            - --run.when_done=serve  # the end of the budget is not an exit a restart would undo
            - --dqn.replay_snapshot=true  # a rescheduled DQN learner keeps its replay memory
          ports:
            - {name: control, containerPort: 5555}
            - {name: experience, containerPort: 5556}
            - {name: weights, containerPort: 5557}
            - {name: policy, containerPort: 5558}
            - {name: metrics, containerPort: 9100}
          startupProbe:  # resuming a large replay snapshot takes minutes: up to 10 before liveness counts
            httpGet: {path: /healthz, port: metrics}
            periodSeconds: 10
            failureThreshold: 60
          readinessProbe:  # bound and serving
            httpGet: {path: /readyz, port: metrics}
            periodSeconds: 10
            failureThreshold: 3
          livenessProbe:  # its loop is turning
            httpGet: {path: /healthz, port: metrics}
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
            - {name: authorized, mountPath: /keys/authorized, readOnly: true}
            - {name: shm, mountPath: /dev/shm}
            - {name: work, mountPath: /home/doomfleet/work}
            - {name: tmp, mountPath: /tmp}
      volumes:
        - name: keys  # learner.key, learner.key_secret
          secret:
            secretName: doomfleet-learner-keys
            defaultMode: 0440  # root and the pod's group (fsGroup) only
        - name: authorized  # actor1.key, client1.key, ...: all of them, no list to keep in step
          secret:
            secretName: doomfleet-authorized-keys
            defaultMode: 0440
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
---
# A node drain waits for the learner instead of evicting it mid-run: delete its pod yourself
# (SIGTERM: a final checkpoint) when the drain should go on; it resumes on another node.
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: doomfleet-learner
spec:
  minAvailable: 1
  selector:
    matchLabels:
      app.kubernetes.io/component: learner
