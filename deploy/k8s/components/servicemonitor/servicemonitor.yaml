apiVersion: monitoring.coreos.com/v1
kind: ServiceMonitor
metadata:
  name: doomfleet-learner
  labels:
    app.kubernetes.io/component: learner
spec:
  selector:
    matchLabels:
      app.kubernetes.io/component: learner
  endpoints:
    - port: metrics
      path: /metrics
      interval: 15s
