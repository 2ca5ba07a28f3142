# Optional: a Prometheus Operator ServiceMonitor that scrapes the learner's /metrics.
apiVersion: kustomize.config.k8s.io/v1alpha1
kind: Component
resources:
  - servicemonitor.yaml
