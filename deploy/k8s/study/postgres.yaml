# The study's storage: one PostgreSQL on a volume claim, where Optuna keeps the trials (the
# workers meet there; the study file is kept there too). A StatefulSet of one: rescheduled, it
# comes back with its volume, and the workers' connections find it under the same name.
apiVersion: v1
kind: Service
metadata:
  name: doomfleet-study-db
  labels:
    app.kubernetes.io/component: study-db
spec:
  selector: {app.kubernetes.io/component: study-db}
  ports:
    - {name: postgres, port: 5432, targetPort: postgres}
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: doomfleet-study-db
  labels:
    app.kubernetes.io/component: study-db
  annotations:
    checkov.io/skip1: CKV_K8S_43=a tag here - pin the digest your registry gave in the kustomization's images (digest:)
spec:
  serviceName: doomfleet-study-db
  replicas: 1
  selector:
    matchLabels: {app.kubernetes.io/component: study-db}
  template:
    metadata:
      labels:
        app.kubernetes.io/component: study-db
    spec:
      automountServiceAccountToken: false
      securityContext:  # any user will do for the official image, given a data folder of its own (the volume's)
        runAsNonRoot: true
        runAsUser: 10999
        runAsGroup: 10999
        fsGroup: 10999
        seccompProfile: {type: RuntimeDefault}
      containers:
        - name: postgres
          image: postgres
          imagePullPolicy: Always
          env:
            - {name: POSTGRES_USER, value: doomfleet}
            - {name: POSTGRES_DB, value: studies}
            - {name: PGDATA, value: /var/lib/postgresql/data/pgdata}
            - {name: POSTGRES_PASSWORD_FILE, value: /run/secrets/study-db/password}
          ports:
            - {name: postgres, containerPort: 5432}
          readinessProbe:
            exec:
              command: [pg_isready, -h, 127.0.0.1, -U, doomfleet, -d, studies]
            periodSeconds: 10
          livenessProbe:
            exec:
              command: [pg_isready, -h, 127.0.0.1, -U, doomfleet, -d, studies]
            initialDelaySeconds: 30
            periodSeconds: 20
            failureThreshold: 6
          resources:
            requests: {cpu: 500m, memory: 512Mi}
            limits: {cpu: "2", memory: 2Gi}
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: {drop: [ALL]}
          volumeMounts:
            - {name: data, mountPath: /var/lib/postgresql/data}
            - {name: run, mountPath: /var/run/postgresql}
            - {name: tmp, mountPath: /tmp}
            - {name: secret, mountPath: /run/secrets/study-db, readOnly: true}
      volumes:
        - name: secret
          secret:
            secretName: doomfleet-study-db
            items: [{key: password, path: password}]
            defaultMode: 0440
        - name: run
          emptyDir: {}
        - name: tmp
          emptyDir: {}
  volumeClaimTemplates:
    - metadata:
        name: data
      spec:
        accessModes: [ReadWriteOnce]
        resources:
          requests: {storage: 5Gi}
