# A Zenoh router, the coordinator with its store on a volume, and scalable workers.
#   docker compose -f docker/compose.yaml up -d --build --scale worker=4
#   wsweep submit configs/quick.yaml --connect tcp/localhost:7447 --wait     (from the host)
# Every wsweep process connects to the router; only the router's port is published.
# That port admits anyone who can reach it: publish it as "127.0.0.1:7447:7447", or
# secure it (TLS, mutual TLS, user/password) as docs/deployment.md shows.
name: wsweep

x-wsweep: &wsweep
  build:
    context: ..
    dockerfile: docker/Dockerfile
  image: wsweep:latest
  init: true
  restart: unless-stopped

services:
  router:
    image: eclipse/zenoh:1.10.2  # the Zenoh release of eclipse-zenoh in pyproject.toml
    init: true
    command: ["-c", "/etc/zenoh/router.json5"]
    volumes:
      - ./zenoh-router.json5:/etc/zenoh/router.json5:ro
    ports:
      - "7447:7447"
    restart: unless-stopped

  coordinator:
    <<: *wsweep
    # A router itself, joined to the one above, and listening only inside its container
    # (so nothing reaches it but through the router). SIGTERM stops it cleanly; started
    # again on the same store, it carries every sweep on.
    command: ["coordinator", "--connect", "tcp/router:7447", "--listen", "tcp/127.0.0.1:7447",
              "--no-multicast-scouting", "--db", "/data/sweeps.db"]
    volumes:
      - store:/data
    depends_on:
      - router

  worker:
    <<: *wsweep
    # One process per container: scale with --scale worker=N. A worker started before the
    # router or the coordinator waits for them; SIGTERM lets it finish the job in hand.
    command: ["worker", "--connect", "tcp/router:7447", "--no-multicast-scouting", "--procs", "1"]
    stop_grace_period: 1m
    depends_on:
      - coordinator

volumes:
  store:
