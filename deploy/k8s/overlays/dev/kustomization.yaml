# A small run to try the cluster: the basic preset, one actor, small requests.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: doomfleet-dev
resources:
  - namespace.yaml
  - ../../base
replicas:
  - name: doomfleet-actor
    count: 1
patches:
  - target: {kind: StatefulSet, name: doomfleet-learner}
    patch: |-
      - op: replace
        path: /spec/template/spec/containers/0/args/2
        value: --config=/opt/doomfleet/configs/basic.toml
      - op: replace
        path: /spec/template/spec/containers/0/resources/requests
        value: {cpu: "1", memory: 2Gi}
      - op: replace
        path: /spec/volumeClaimTemplates/0/spec/resources/requests/storage
        value: 2Gi
