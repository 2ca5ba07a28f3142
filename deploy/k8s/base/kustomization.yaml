# doomfleet on Kubernetes: the learner (a StatefulSet of one, its run on a volume claim), actors
# (a Deployment pointed at the learner's stable name), the policy service (a Deployment with a
# Service), and who may reach them. CURVE keys are Secrets made from `doomfleet keys` (see
# deploy/README.md); they are never part of these files.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
labels:
  - pairs:
      app.kubernetes.io/name: doomfleet
      app.kubernetes.io/part-of: doomfleet
    includeSelectors: false
resources:
  - learner.yaml
  - actors.yaml
  - policy.yaml
  - networkpolicy.yaml
images:
  - name: doomfleet
    newName: doomfleet
    newTag: latest
