# doomfleet on Kubernetes: the learner (a StatefulSet of one, its run on a volume claim, serving
# its final weights once the run is over), actors (a Job pointed at the learner's stable name,
# done when the run is), and who may reach them. Clients query the learner's policy port
# (doomfleet-learner:5558), during the run and after it. CURVE keys are Secrets made from
# `doomfleet keys` (see deploy/README.md); they are never part of these files.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
labels:
  - pairs:
      app.kubernetes.io/name: doomfleet
      app.kubernetes.io/part-of: doomfleet
    includeSelectors: false
    includeTemplates: true  # on the pods too, where dashboards and policies look
resources:
  - learner.yaml
  - actors.yaml
  - networkpolicy.yaml
images:
  - name: doomfleet
    newName: doomfleet
    newTag: "0.1.0"
