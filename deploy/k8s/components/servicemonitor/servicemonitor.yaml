apiVersion: monitoring.coreos.com/v1
kind: ServiceMonitor
metadata:
  name: doomfleet-learner
  labels:
    app.kubernetes.io/component: learner
    # kube-prometheus-stack's Prometheus picks ServiceMonitors labelled with its Helm release's
    # name (its serviceMonitorSelector); give yours if it is not this one
    release: kube-prometheus-stack
spec:
  selector:
    matchLabels:
      app.kubernetes.io/component: learner
  endpoints:
    - port: metrics
      path: /metrics
      interval: 15s
