# The thesis's task at scale: DeathMatch, 32 actors, a pinned image, Prometheus scraping, the
# learner scheduled first (components/priority).
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: doomfleet
resources:
  - namespace.yaml
  - ../../base
components:
  - ../../components/servicemonitor
  - ../../components/priority
images:  # the project's version, pushed to your registry
  - name: doomfleet
    newName: registry.example.com/doomfleet
    newTag: "0.1.0"
patches:
  - target: {kind: StatefulSet, name: doomfleet-learner}
    patch: |-
      apiVersion: apps/v1
      kind: StatefulSet
      metadata:
        name: doomfleet-learner
      spec:
        template:
          spec:
            containers:
              - name: learner
                env:
                  - {name: DOOMFLEET_TORCH_THREADS, value: "4"}
                resources:
                  requests: {cpu: "4", memory: 16Gi}
                  limits: {memory: 32Gi}
        volumeClaimTemplates:
          - metadata:
              name: runs
            spec:
              accessModes: [ReadWriteOnce]
              resources:
                requests: {storage: 100Gi}
  - target: {kind: Job, name: doomfleet-actor}
    patch: |-
      apiVersion: batch/v1
      kind: Job
      metadata:
        name: doomfleet-actor
      spec:
        parallelism: 32
