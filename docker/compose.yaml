# The coordinator (its own Zenoh router) with its store and its role credentials on volumes,
# and scalable workers.
#   docker compose -f docker/compose.yaml up -d --build --scale worker=4
#   docker compose -f docker/compose.yaml cp coordinator:/secrets/user.json5 .       (once)
#   wsweep submit configs/quick.yaml --connect tcp/localhost:7447 -c user.json5 --wait
# The coordinator listens beyond loopback, so it is secure by default: it makes one credential
# per role in /secrets (a volume the workers mount read-only) and admits only their holders,
# each to its own part (see "Security" in the README).
name: wsweep

x-wsweep: &wsweep
  build:
    context: ..
    dockerfile: docker/Dockerfile
  image: wsweep:latest
  init: true
  restart: unless-stopped

services:
  coordinator:
    <<: *wsweep
    # SIGTERM stops it cleanly; started again on the same store, it carries every sweep on.
    command: ["coordinator", "--listen", "tcp/0.0.0.0:7447", "--no-multicast-scouting",
              "--db", "/data/sweeps.db", "--secrets", "/secrets"]
    volumes:
      - store:/data
      - secrets:/secrets
    ports:
      - "7447:7447"

  worker:
    <<: *wsweep
    # One process per container: scale with --scale worker=N. A worker started before the
    # coordinator made its credentials exits and is restarted; one started before the
    # coordinator listens waits for it. SIGTERM lets it finish the job in hand.
    command: ["worker", "--connect", "tcp/coordinator:7447", "-c", "/secrets/worker.json5", "--procs", "1"]
    volumes:
      - secrets:/secrets:ro
    stop_grace_period: 1m
    depends_on:
      - coordinator

volumes:
  store:
  secrets:
