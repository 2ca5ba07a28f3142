# A learner, N actors, a policy service and TensorBoard on one machine (or a swarm):
#
#   docker compose -p doomfleet -f deploy/compose.yaml run --rm keys      # once: CURVE keys into the keys volume
#   docker compose -p doomfleet -f deploy/compose.yaml up -d --scale actor=4
#
# Build the image first (deploy/README.md, "The image": localhost/doomfleet:0.1.0): compose runs
# it by that name and builds only where it is missing, and docker-compose 1.29 builds without
# BuildKit, which the Dockerfile needs. (docker-compose 1.29 and podman-compose take the same
# arguments; no top-level `name:` here, which 1.29 rejects: -p names the project.) The learner keeps its run in the runs volume
# (/runs/main): restarted after a failure, it carries the run on, replay memory included. A
# finished run stays finished: learner and actors exit 0 at the budget and restart only on
# failure. The policy service answers PolicyClient requests on port 5558 with the learner's
# latest weights; `serve` answers on 5560 from the newest checkpoint on the volume, after the
# run too: started before the learner's first checkpoint, it waits for it, then follows each
# newer one.

x-image: &image
  image: ${DOOMFLEET_IMAGE:-localhost/doomfleet:0.1.0}  # the image deploy/README.md builds; DOOMFLEET_IMAGE names another
  build:
    context: ..
    dockerfile: deploy/Dockerfile

services:
  keys:
    <<: *image
    profiles: ["setup"]
    command: ["keys", "/keys", "--actors", "1", "--clients", "1"]
    volumes:
      - keys:/keys

  learner:
    <<: *image
    command: ["learner", "--run-dir", "/runs/main", "--config", "/opt/doomfleet/configs/deathmatch.toml",
              "--service.host", "0.0.0.0", "--service.keys", "/keys/learner", "--service.metrics_port", "9100",
              "--run.torch_threads", "2", "--dqn.replay_snapshot", "true"]
    volumes:
      - runs:/runs
      - keys:/keys:ro
    ports:
      - "5558:5558"
      - "9100:9100"
    shm_size: "1gb"
    stop_grace_period: 3m
    restart: on-failure
    healthcheck:  # the image has python3 only (Debian's)
      test: ["CMD", "python3", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:9100/readyz')"]
      interval: 10s
      timeout: 5s
      retries: 3
      start_period: 60s

  actor:
    <<: *image
    command: ["actor", "--learner", "tcp://learner:5555", "--workers", "1", "--keys", "/keys/actor1",
              "--health-port", "9101"]
    volumes:
      - keys:/keys:ro
    depends_on:
      learner:
        condition: service_healthy
    restart: on-failure  # exits 0 when the learner says the run is over
    healthcheck:  # unhealthy while its workers hear nothing from the learner (a key it does not list)
      test: ["CMD", "python3", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:9101/readyz')"]
      interval: 10s
      timeout: 5s
      retries: 3
      start_period: 60s

  serve:
    <<: *image
    # a key pair of its own (never the learner's secret); clients name it: server_key="policy.key"
    command: ["serve", "/runs/main", "--host", "0.0.0.0", "--port", "5560", "--keys", "/keys/policy"]
    volumes:
      - runs:/runs:ro
      - keys:/keys:ro
    ports:
      - "5560:5560"
    depends_on:
      learner:
        condition: service_healthy
    restart: unless-stopped

  tensorboard:
    <<: *image
    entrypoint: ["tensorboard"]
    command: ["--logdir", "/runs", "--host", "0.0.0.0", "--port", "6006"]
    volumes:
      - runs:/runs:ro
    ports:
      - "6006:6006"
    restart: unless-stopped

volumes:
  runs:
  keys:
