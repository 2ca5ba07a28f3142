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
    newTag: "0.3.0"
replicas:
  - name: doomfleet-actor
    count: 60
patches:
  - target: {kind: StatefulSet, name: doomfleet-learner}
    patch: |-
      - op: replace
        path: /spec/template/spec/containers/0/image
        value: doomfleet-cuda
      - op: replace
        path: /spec/template/spec/containers/0/args/2
        value: --config=/opt/doomfleet/configs/deathmatch_gpu.toml
      - op: add
        path: /spec/template/spec/containers/0/args/-
        value: --run.device=cuda
      - op: add
        path: /spec/template/spec/containers/0/resources/limits/nvidia.com~1gpu
        value: 1
      - op: add
        path: /spec/template/spec/tolerations
        value: [{key: nvidia.com/gpu, operator: Exists, effect: NoSchedule}]
