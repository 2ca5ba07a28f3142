# prod's actors as a Deployment, for the autoscaler (autoscaler.yaml): the pod template of
# base/actors.yaml's Job (tests/deploy/test_manifests.py holds the two equal), but for the
# restart policy a Deployment must have (Always) and --when-done=wait: told the run is over, an
# actor stays up, not ready, rather than exit and be started again.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: doomfleet-actor
  labels:
    app.kubernetes.io/component: actor
  annotations:  # checkov's checks that these manifests do not follow, each with its reason
    checkov.io/skip1: CKV_K8S_15=IfNotPresent, by choice - an image loaded onto the nodes (kind, k3s) has no registry to pull from
    checkov.io/skip2: CKV_K8S_43=a tag here, the project's version - pin the digest your registry gave in the overlay's images (digest:)
spec:  # no replicas: the autoscaler (autoscaler.yaml) sets them
  selector:
    matchLabels:
      app.kubernetes.io/component: actor
  template:
    metadata:
      labels:
        app.kubernetes.io/component: actor
    spec:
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
            - --when-done=wait  # a Deployment restarts what exits: when the run is over, stay up, not ready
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
