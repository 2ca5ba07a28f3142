# Only the study's workers reach its database; the workers reach nothing but the database (and
# DNS): each trial's learner and actors talk within the worker's own pod, on loopback.
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: doomfleet-study-db
spec:
  podSelector:
    matchLabels: {app.kubernetes.io/component: study-db}
  policyTypes: [Ingress]
  ingress:
    - from:
        - podSelector:
            matchLabels: {app.kubernetes.io/component: study-worker}
      ports:
        - {port: 5432, protocol: TCP}
---
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: doomfleet-study-worker
spec:
  podSelector:
    matchLabels: {app.kubernetes.io/component: study-worker}
  policyTypes: [Ingress, Egress]
  ingress: []
  egress:
    - to:
        - podSelector:
            matchLabels: {app.kubernetes.io/component: study-db}
      ports:
        - {port: 5432, protocol: TCP}
    - ports:  # the cluster's DNS, to find the database's name
        - {port: 53, protocol: UDP}
        - {port: 53, protocol: TCP}
