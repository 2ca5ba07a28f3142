# prod's run with a group of 2 learners (--group.learners; docs/several-learners.md): the
# StatefulSet's pods doomfleet-learner-0 and -1, each with a volume of its own, meet at rank 0's
# port 29500 (torch.distributed, gloo) and average every update's gradients. Actors are given
# rank 0's address; rank 0 sends each new actor to the rank with the fewest. A rank that fails
# makes the others fail at their next collective: Kubernetes starts each pod again, and the group
# resumes from the newest checkpoint every rank holds.
#
#   kubectl apply -k deploy/k8s/overlays/group
#
# Needs Kubernetes 1.28 or later (the pod-index label gives each pod its rank).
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
          name: DOOMFLEET_RANK  # the pod's ordinal
          valueFrom: {fieldRef: {fieldPath: "metadata.labels['apps.kubernetes.io/pod-index']"}}
      - {op: add, path: /spec/template/spec/containers/0/args/-, value: --group.learners=2}
      - {op: add, path: /spec/template/spec/containers/0/args/-, value: --group.rank=$(DOOMFLEET_RANK)}
      - {op: add, path: /spec/template/spec/containers/0/args/-, value: "--group.rendezvous=tcp://doomfleet-learner-0.doomfleet-learner:29500"}
      - {op: add, path: /spec/template/spec/containers/0/args/-, value: "--group.addresses=tcp://doomfleet-learner-{rank}.doomfleet-learner:{port}"}
      - {op: add, path: /spec/template/spec/containers/0/args/-, value: --group.port_stride=0}  # a pod each: the same ports
      - {op: add, path: /spec/template/spec/containers/0/ports/-, value: {name: rendezvous, containerPort: 29500}}
  # a node drain waits (as for one learner): an evicted rank would stop the whole group
  - target: {kind: PodDisruptionBudget, name: doomfleet-learner}
    patch: |-
      - {op: replace, path: /spec/minAvailable, value: 2}
  # the ranks find each other by name before they are ready (they become ready only together)
  - target: {kind: Service, name: doomfleet-learner}
    patch: |-
      - {op: add, path: /spec/publishNotReadyAddresses, value: true}
  # actors are given rank 0's address, which places them
  - target: {kind: Job, name: doomfleet-actor}
    patch: |-
      - {op: test, path: /spec/template/spec/containers/0/args/1, value: "--learner=tcp://doomfleet-learner:5555"}
      - {op: replace, path: /spec/template/spec/containers/0/args/1, value: "--learner=tcp://doomfleet-learner-0.doomfleet-learner:5555"}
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
