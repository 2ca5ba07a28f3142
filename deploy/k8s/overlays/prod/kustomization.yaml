# The thesis's task at scale: DeathMatch, 32 actors, a pinned image, Prometheus scraping.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: doomfleet
resources:
  - namespace.yaml
  - ../../base
components:
  - ../../components/servicemonitor
images:
  - name: doomfleet
    newName: registry.example.com/doomfleet
    newTag: "0.3.0"
replicas:
  - name: doomfleet-actor
    count: 32
patches:
  - target: {kind: StatefulSet, name: doomfleet-learner}
    patch: |-
      - op: replace
        path: /spec/template/spec/containers/0/resources
        value: {requests: {cpu: "4", memory: 16Gi}, limits: {memory: 32Gi}}
      - op: replace
        path: /spec/template/spec/containers/0/args/6
        value: --run.torch_threads=4
      - op: replace
        path: /spec/volumeClaimTemplates/0/spec/resources/requests/storage
        value: 100Gi
