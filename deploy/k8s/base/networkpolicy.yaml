# Actors reach the learner's control, experience and weights ports; clients (pods labelled
# doomfleet/client: "true") its control and policy ports; the metrics port is open to the
# monitoring namespace (Prometheus). Actors serve only their probes (--health-port 9101, for the
# kubelet, which NetworkPolicies do not filter): no policy here opens anything else to them.
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: doomfleet-learner
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/component: learner
  policyTypes: [Ingress]
  ingress:
    - from:
        - podSelector:
            matchLabels:
              app.kubernetes.io/component: actor
      ports:
        - {port: 5555, protocol: TCP}
        - {port: 5556, protocol: TCP}
        - {port: 5557, protocol: TCP}
    - from:
        - podSelector:
            matchLabels:
              doomfleet/client: "true"
      ports:
        - {port: 5555, protocol: TCP}
        - {port: 5558, protocol: TCP}
    - from:
        - namespaceSelector:
            matchLabels:
              kubernetes.io/metadata.name: monitoring
      ports:
        - {port: 9100, protocol: TCP}
---
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: doomfleet-actor
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/component: actor
  policyTypes: [Ingress]
