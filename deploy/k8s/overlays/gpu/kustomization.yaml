# The thesis's task with the learner on a GPU: prod's run, its learner on a node with an NVIDIA
# GPU (the device plugin's nvidia.com/gpu), the CUDA image (deploy/Dockerfile with
# --build-arg TORCH_BUILD=cuda), configs/deathmatch_gpu.toml (LSTM-A3C, batches of 32
# rollouts) and 60 actors to feed it. Actors keep the CPU image.
#
#   kubectl apply -k deploy/k8s/overlays/gpu
#
# Not yet run on a cluster with GPUs (built and validated offline only; BENCHMARKS.md).
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - ../prod
images:
  - name: doomfleet-cuda
    newName: registry.example.com/doomfleet-cuda
    newTag: "0.1.0"
patches:
  - target: {kind: StatefulSet, name: doomfleet-learner}
    patch: |-
      apiVersion: apps/v1
      kind: StatefulSet
      metadata:
        name: doomfleet-learner
      spec:
        template:
          spec:
            tolerations:
              - {key: nvidia.com/gpu, operator: Exists, effect: NoSchedule}
            containers:
              - name: learner
                image: doomfleet-cuda
                env:
                  - {name: DOOMFLEET_CONFIG, value: /opt/doomfleet/configs/deathmatch_gpu.toml}
                  - {name: DOOMFLEET_DEVICE, value: cuda}
                resources:
                  limits: {nvidia.com/gpu: 1}
  - target: {kind: Job, name: doomfleet-actor}
    patch: |-
      apiVersion: batch/v1
      kind: Job
      metadata:
        name: doomfleet-actor
      spec:
        parallelism: 60
