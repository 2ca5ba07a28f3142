# Prometheus scrapes each actor's /metrics (its health port, 9101): a headless Service over the
# actor pods for the Prometheus Operator's ServiceMonitor to find them by, and the ingress to
# that port from the monitoring namespace (base/networkpolicy.yaml lets nothing else in).
apiVersion: v1
kind: Service
metadata:
  name: doomfleet-actor
  labels:
    app.kubernetes.io/component: actor
spec:
  clusterIP: None
  selector:
    app.kubernetes.io/component: actor
  ports:
    - {name: health, port: 9101, targetPort: health}
---
apiVersion: monitoring.coreos.com/v1
kind: ServiceMonitor
metadata:
  name: doomfleet-actor
  labels:
    app.kubernetes.io/component: actor
    release: kube-prometheus-stack  # as the learner's (components/servicemonitor)
spec:
  selector:
    matchLabels:
      app.kubernetes.io/component: actor
  endpoints:
    - port: health
      path: /metrics
      interval: 15s
---
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: doomfleet-actor-metrics
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/component: actor
  policyTypes: [Ingress]
  ingress:
    - from:
        - namespaceSelector:
            matchLabels:
              kubernetes.io/metadata.name: monitoring
      ports:
        - {port: 9101, protocol: TCP}
