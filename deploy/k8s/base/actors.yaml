# Stateless actors, as many as you pay for: a Job whose pods run until the learner says the run
# is over (each then exits 0 and the Job completes; one that fails restarts in place). Change
# their number while they run:
#   kubectl -n doomfleet patch job doomfleet-actor --type merge -p '{"spec":{"parallelism":64}}'
apiVersion: batch/v1
kind: Job
metadata:
  name: doomfleet-actor
  labels:
    app.kubernetes.io/component: actor
  annotations:  # checkov's checks that these manifests do not follow, each with its reason
    checkov.io/skip1: CKV_K8S_15=IfNotPresent, by choice - an image loaded onto the nodes (kind, k3s) has no registry to pull from
    checkov.io/skip2: CKV_K8S_43=a tag here, the project's version - pin the digest your registry gave in the overlay's images (digest:)
spec:
  parallelism: 2
  backoffLimit: 1000  # restarts after failures (a learner that is rescheduled is not one)
  template:
    metadata:
      labels:
        app.kubernetes.io/component: actor
    spec:
      restartPolicy: OnFailure
      terminationGracePeriodSeconds: 30
      automountServiceAccountToken: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile: {type: RuntimeDefault}
      containers:
        - name: actor
          image: doomfleet
          imagePullPolicy: IfNotPresent
          args:
            - actor
            - --learner=tcp://doomfleet-learner:5555
            - --workers=1  # one worker per pod and per core (its games: the preset's run.games_per_actor); add pods, not workers
            - --keys=/keys/actor
            - --health-port=9101
            - --health-host=0.0.0.0
          ports:
            - {name: health, containerPort: 9101}
          # Ready while its worker hears from the learner: an actor whose key the learner does not
          # list shows 0/1 READY, and `kubectl describe` its /readyz body (what is missing). A
          # NetworkPolicy never blocks the kubelet's probes from the pod's own node.
          readinessProbe:
            httpGet: {path: /readyz, port: health}
            periodSeconds: 10
            failureThreshold: 3
          livenessProbe:  # the supervisor's loop; waiting for a learner that is away is no failure
            httpGet: {path: /healthz, port: health}
            initialDelaySeconds: 10
            periodSeconds: 20
            failureThreshold: 3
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
            defaultMode: 0440
        - name: shm
          emptyDir: {medium: Memory, sizeLimit: 256Mi}
        - name: work
          emptyDir: {}
        - name: tmp
          emptyDir: {}
