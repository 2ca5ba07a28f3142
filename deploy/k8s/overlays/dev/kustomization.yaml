# A small run to try the cluster: the basic preset, one actor, small requests, in the namespace
# doomfleet-dev (its Secrets: deploy/README.md with -n doomfleet-dev).
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: doomfleet-dev
resources:
  - namespace.yaml
  - ../../base
images:  # the image you built (deploy/README.md: localhost/doomfleet:0.1.0, podman's and docker's one name for it), loaded onto the nodes
  - name: doomfleet
    newName: localhost/doomfleet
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
                  - {name: DOOMFLEET_CONFIG, value: /opt/doomfleet/configs/basic.toml}
                  - {name: DOOMFLEET_TORCH_THREADS, value: "1"}
                resources:
                  requests: {cpu: "1", memory: 2Gi}
        volumeClaimTemplates:
          - metadata:
              name: runs
            spec:
              accessModes: [ReadWriteOnce]
              resources:
                requests: {storage: 2Gi}
  - target: {kind: Job, name: doomfleet-actor}
    patch: |-
      apiVersion: batch/v1
      kind: Job
      metadata:
        name: doomfleet-actor
      spec:
        parallelism: 1
