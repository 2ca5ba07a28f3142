# Optional (prod has it): a PriorityClass that puts the learner ahead of its actors in the
# scheduler's queue. It never preempts (preemptionPolicy: Never): a full cluster keeps its other
# pods, and the learner waits for room. A PriorityClass belongs to the whole cluster, not to a
# namespace: one overlay per cluster should carry this component (deleting that overlay deletes it).
apiVersion: kustomize.config.k8s.io/v1alpha1
kind: Component
resources:
  - priorityclass.yaml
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
            priorityClassName: doomfleet-learner
