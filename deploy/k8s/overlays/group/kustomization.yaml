# prod's run with a group of 2 learners (--group.learners; learner/lockstep.py): the StatefulSet's
# pods doomfleet-learner-0 and -1, each with a volume of its own, meet at rank 0's port 29500
# (torch.distributed, gloo) and average every update's gradients. Actors are given rank 0's
# address; rank 0 sends each new actor to the rank with the fewest.
#
#   kubectl apply -k deploy/k8s/overlays/group
#
# Work in progress: not yet run, on a cluster or here.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - ../prod
patches:
  - target: {kind: StatefulSet, name: doomfleet-learner}
    patch: |-
      - {op: replace, path: /spec/replicas, value: 2}
      - {op: add, path: /spec/podManagementPolicy, value: Parallel}  # the ranks wait for each other at start
      - op: add
        path: /spec/template/spec/containers/0/env/-
        value:
          name: DOOMFLEET_RANK  # the pod's ordinal (Kubernetes 1.28+)
          valueFrom: {fieldRef: {fieldPath: "metadata.labels['apps.kubernetes.io/pod-index']"}}
      - {op: add, path: /spec/template/spec/containers/0/args/-, value: --group.learners=2}
      - {op: add, path: /spec/template/spec/containers/0/args/-, value: --group.rank=$(DOOMFLEET_RANK)}
      - {op: add, path: /spec/template/spec/containers/0/args/-, value: "--group.rendezvous=tcp://doomfleet-learner-0.doomfleet-learner:29500"}
      - {op: add, path: /spec/template/spec/containers/0/args/-, value: "--group.addresses=tcp://doomfleet-learner-{rank}.doomfleet-learner:{port}"}
      - {op: add, path: /spec/template/spec/containers/0/args/-, value: --group.port_stride=0}
      - {op: add, path: /spec/template/spec/containers/0/ports/-, value: {name: rendezvous, containerPort: 29500}}
  # the ranks reach each other on every port: gloo's connections use ports of the kernel's choosing
  - target: {kind: NetworkPolicy, name: doomfleet-learner}
    patch: |-
      - op: add
        path: /spec/ingress/-
        value:
          from:
            - podSelector:
                matchLabels:
                  app.kubernetes.io/component: learner
