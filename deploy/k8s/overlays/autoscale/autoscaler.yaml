# Scales the actors on doomfleet_actor_unblocked_ratio, prometheus-adapter's per-pod figure of
# 1 - rate(doomfleet_actor_credit_wait_seconds_by_worker_total[2m]): the share of the time an
# actor is not waiting for the learner's credit. The autoscaler keeps its average near 0.9: all
# of the time free (1.0) grows the Deployment, less than 0.9 shrinks it.
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: doomfleet-actor
  labels:
    app.kubernetes.io/component: actor
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: doomfleet-actor
  minReplicas: 2
  maxReplicas: 64
  metrics:
    - type: Pods
      pods:
        metric:
          name: doomfleet_actor_unblocked_ratio
        target:
          type: AverageValue
          averageValue: 900m
  behavior:
    scaleUp:  # a few actors at a time: each new one's first minute is its game's start and the learner's welcome
      stabilizationWindowSeconds: 60
      policies:
        - {type: Pods, value: 4, periodSeconds: 60}
    scaleDown:
      stabilizationWindowSeconds: 300
      policies:
        - {type: Percent, value: 25, periodSeconds: 60}
