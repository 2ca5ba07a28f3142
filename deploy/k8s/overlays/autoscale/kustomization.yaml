# prod's run with actors that scale themselves on the learner's spare intake: a Deployment of
# actors (in place of prod's Job) and a HorizontalPodAutoscaler on how much of the time they
# are NOT waiting for the learner's credit. Actors that never wait mean the learner could take in
# more: it adds pods; actors that wait much of the time mean more than it takes in: it removes
# some. Each actor serves that figure on /metrics (docs/metrics.md, `actor/`); Prometheus scrapes
# it through the ServiceMonitor here, and prometheus-adapter turns it into the pods metric the
# autoscaler reads (its rule: deploy/README.md, "Actors that scale themselves").
#
#   kubectl apply -k deploy/k8s/overlays/autoscale
#
# Needs what prod needs (the Prometheus Operator's CRDs) and prometheus-adapter with that rule.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: doomfleet
resources:
  - ../prod
  - actors.yaml
  - autoscaler.yaml
  - monitoring.yaml
labels:
  - pairs:
      app.kubernetes.io/name: doomfleet
      app.kubernetes.io/part-of: doomfleet
    includeSelectors: false
    includeTemplates: true
images:  # as prod's
  - name: doomfleet
    newName: registry.example.com/doomfleet
    newTag: "0.1.0"
patches:
  - target: {kind: Job, name: doomfleet-actor}  # the Deployment below takes its place
    patch: |-
      $patch: delete
      apiVersion: batch/v1
      kind: Job
      metadata:
        name: doomfleet-actor
