# The policy service: `doomfleet serve` of a run copied to the models volume (its config.json
# and checkpoints/), for clients. The learner itself answers on doomfleet-learner:5558 with
# its latest weights.
apiVersion: v1
kind: Service
metadata:
  name: doomfleet-policy
  labels:
    app.kubernetes.io/component: policy
spec:
  selector:
    app.kubernetes.io/component: policy
  ports:
    - {name: policy, port: 5560, targetPort: policy}
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: doomfleet-policy
  labels:
    app.kubernetes.io/component: policy
spec:
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/component: policy
  template:
    metadata:
      labels:
        app.kubernetes.io/component: policy
    spec:
      terminationGracePeriodSeconds: 15
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
      containers:
        - name: policy
          image: doomfleet
          args:
            - serve
            - /models/main  # a run directory: its latest checkpoint
            - --host=0.0.0.0
            - --port=5560
            - --keys=/keys/learner  # a server's key folder: it admits the authorized clients
          ports:
            - {name: policy, containerPort: 5560}
          readinessProbe:
            tcpSocket: {port: policy}
            periodSeconds: 10
          livenessProbe:
            tcpSocket: {port: policy}
            initialDelaySeconds: 30
            periodSeconds: 20
          resources:
            requests: {cpu: 500m, memory: 1Gi}
            limits: {memory: 2Gi}
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: {drop: [ALL]}
          volumeMounts:
            - {name: models, mountPath: /models, readOnly: true}
            - {name: keys, mountPath: /keys/learner, readOnly: true}
            - {name: tmp, mountPath: /tmp}
      volumes:
        - name: models
          persistentVolumeClaim:
            claimName: doomfleet-models
            readOnly: true
        - name: keys
          secret:
            secretName: doomfleet-learner-keys
            items:
              - {key: learner.key, path: learner.key}
              - {key: learner.key_secret, path: learner.key_secret}
              - {key: client1.key, path: authorized/client1.key}
        - name: tmp
          emptyDir: {}
---
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: doomfleet-models
  labels:
    app.kubernetes.io/component: policy
spec:
  accessModes: [ReadOnlyMany]
  resources:
    requests: {storage: 2Gi}
