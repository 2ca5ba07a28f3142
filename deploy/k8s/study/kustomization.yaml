# A study on Kubernetes (docs/studies.md): N trial workers as an Indexed Job, each running
# `doomfleet study` on the same study file (a ConfigMap made from study.toml) against a
# PostgreSQL StatefulSet, where Optuna gives each trial to one worker; each trial is a whole
# `doomfleet train` run inside its worker's pod. A worker that is evicted or killed leaves its
# trial to the others (its lease lapses in a minute); the Job replaces the pod and it carries on.
# The database's password is a Secret you make, never part of these files: the password for
# the database, and the URL the workers meet at, which holds it:
#   kubectl create namespace doomfleet-study
#   PW=$(openssl rand -hex 16)
#   kubectl -n doomfleet-study create secret generic doomfleet-study-db --from-literal=password="$PW" \
#       --from-literal=url="postgresql://doomfleet:$PW@doomfleet-study-db:5432/studies"
#   kubectl apply -k deploy/k8s/study
#   kubectl -n doomfleet-study logs -f -l app.kubernetes.io/component=study-worker --prefix
#   kubectl -n doomfleet-study exec job/doomfleet-study-worker -- doomfleet study --show basic_dqn \
#       --storage-file /run/secrets/study-db/url
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: doomfleet-study
labels:
  - pairs:
      app.kubernetes.io/name: doomfleet
      app.kubernetes.io/part-of: doomfleet
    includeSelectors: false
    includeTemplates: true
resources:
  - postgres.yaml
  - workers.yaml
  - networkpolicy.yaml
configMapGenerator:
  - name: doomfleet-study
    files:
      - study.toml
images:
  - name: doomfleet
    newName: doomfleet
    newTag: "0.1.0"
  - name: postgres  # Debian's PostgreSQL 16 in the official image; pin the digest your registry gave
    newName: postgres
    newTag: "16.6-bookworm"
