# N study workers as an Indexed Job: pod i runs `doomfleet study` on the study file against the
# database, trials one after another, each a whole `doomfleet train` run (learner and actors in
# this pod, on loopback) until the study has its trials; then every pod exits 0 and the Job
# completes. Add workers while it runs:
#   kubectl -n doomfleet-study patch job doomfleet-study-worker --type merge -p '{"spec":{"parallelism":8,"completions":8}}'
apiVersion: batch/v1
kind: Job
metadata:
  name: doomfleet-study-worker
  labels:
    app.kubernetes.io/component: study-worker
  annotations:
    checkov.io/skip1: CKV_K8S_15=IfNotPresent, by choice - an image loaded onto the nodes (kind, k3s) has no registry to pull from
    checkov.io/skip2: CKV_K8S_43=a tag here, the project's version - pin the digest your registry gave in the kustomization's images (digest:)
    checkov.io/skip3: CKV_K8S_8=a batch worker serves no port to probe; a worker that dies is replaced by the Job and its trial taken by another
    checkov.io/skip4: CKV_K8S_9=a batch worker serves no port to probe; it is ready for nothing but its own trials
spec:
  completionMode: Indexed
  completions: 4
  parallelism: 4
  backoffLimit: 100  # a database not up yet at the start, a node lost: each costs a restart
  template:
    metadata:
      labels:
        app.kubernetes.io/component: study-worker
    spec:
      restartPolicy: OnFailure
      terminationGracePeriodSeconds: 60  # a stopped worker's trial run ends with a checkpoint, and is queued again
      automountServiceAccountToken: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile: {type: RuntimeDefault}
      containers:
        - name: worker
          image: doomfleet
          imagePullPolicy: IfNotPresent
          args:
            - study
            - /etc/doomfleet/study/study.toml
            - --dir=/home/doomfleet/work/study
            - --storage-file=/run/secrets/study-db/url  # postgresql://doomfleet:PASSWORD@doomfleet-study-db:5432/studies
          resources:  # a trial's learner and its actors (the study file's workers = 2)
            requests: {cpu: "3", memory: 6Gi}
            limits: {cpu: "3", memory: 8Gi}
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: {drop: [ALL]}
          volumeMounts:
            - {name: study, mountPath: /etc/doomfleet/study, readOnly: true}
            - {name: secret, mountPath: /run/secrets/study-db, readOnly: true}
            - {name: shm, mountPath: /dev/shm}
            - {name: work, mountPath: /home/doomfleet/work}
            - {name: tmp, mountPath: /tmp}
      volumes:
        - name: study
          configMap: {name: doomfleet-study}
        - name: secret
          secret:
            secretName: doomfleet-study-db
            items: [{key: url, path: url}]
            defaultMode: 0440
        - name: shm
          emptyDir: {medium: Memory, sizeLimit: 1Gi}
        - name: work  # the trials' run directories: this pod's own (a trial moved to another pod starts again)
          emptyDir: {}
        - name: tmp
          emptyDir: {}
