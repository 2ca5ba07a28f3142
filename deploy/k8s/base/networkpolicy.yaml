# Only actors and clients reach the learner's ports, only clients the policy service; the
# metrics port is open to the monitoring namespace (Prometheus).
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
        - podSelector:
            matchLabels:
              doomfleet/client: "true"
      ports:
        - {port: 5555, protocol: TCP}
        - {port: 5556, protocol: TCP}
        - {port: 5557, protocol: TCP}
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
  name: doomfleet-policy
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/component: policy
  policyTypes: [Ingress]
  ingress:
    - from:
        - podSelector:
            matchLabels:
              doomfleet/client: "true"
      ports:
        - {port: 5560, protocol: TCP}
