apiVersion: scheduling.k8s.io/v1
kind: PriorityClass
metadata:
  name: doomfleet-learner
value: 1000
preemptionPolicy: Never
globalDefault: false
description: "doomfleet's learner, the run's one stateful pod: scheduled before its actors, never preempting"
