# Stateless actors: as many as you pay for (kubectl scale deployment doomfleet-actor --replicas N).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: doomfleet-actor
  labels:
    app.kubernetes.io/component: actor
spec:
  replicas: 2
  selector:
    matchLabels:
      app.kubernetes.io/component: actor
  template:
    metadata:
      labels:
        app.kubernetes.io/component: actor
    spec:
      terminationGracePeriodSeconds: 30
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
      containers:
        - name: actor
          image: doomfleet
          args:
            - actor
            - --learner=tcp://doomfleet-learner:5555
            - --workers=1  # one game per pod and per core; scale pods, not workers
            - --keys=/keys/actor
          resources:
            requests: {cpu: "1", memory: 1Gi}
            limits: {cpu: "1", memory: 2Gi}
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: {drop: [ALL]}
          volumeMounts:
            - {name: keys, mountPath: /keys/actor, readOnly: true}
            - {name: shm, mountPath: /dev/shm}
            - {name: work, mountPath: /home/doomfleet/work}
            - {name: tmp, mountPath: /tmp}
      volumes:
        - name: keys  # a folder: actor1.key_secret, learner.key
          secret:
            secretName: doomfleet-actor-keys
        - name: shm
          emptyDir: {medium: Memory, sizeLimit: 256Mi}
        - name: work
          emptyDir: {}
        - name: tmp
          emptyDir: {}
