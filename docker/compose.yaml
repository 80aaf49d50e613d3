# The whole stack: a zenoh router (the official image, the version of the eclipse-zenoh package
# aislesight depends on), the policy cache, two trackers, the gateway with the dashboard on
# http://localhost:8000 and, with the "demo" profile, a simulated fleet.
#   docker compose -f docker/compose.yaml --profile demo up --build
#   podman-compose -f docker/compose.yaml --profile demo up --build
# Production stacks leave the profile out and publish poses from their fleet software on
# tcp/<host>:7447. docs/deploy.md has the hardened variant (TLS, credentials, access control).
name: aislesight

x-service: &service
  image: aislesight:latest
  init: true
  restart: unless-stopped
  environment: &env
    AISLESIGHT_ZENOH_CONNECT: tcp/zenoh-router:7447
    ZENOH_CONFIG: /etc/aislesight/zenoh/client.json5
    AISLESIGHT_LOG_LEVEL: INFO
  depends_on: &after-router
    zenoh-router:
      condition: service_started

services:
  zenoh-router:
    image: eclipse/zenoh:1.10.2
    command: ["-c", "/etc/zenoh/router.json5"]
    restart: unless-stopped
    ports: ["7447:7447"]
    volumes:
      - ../deploy/zenoh:/etc/zenoh:ro

  policy-cache:
    <<: *service
    build:
      context: ..
      dockerfile: docker/Dockerfile
    command: ["policy-cache", "--instance", "policy-cache",
              "--layout", "/usr/share/aislesight/layouts/paper.json"]
    volumes:
      - policies:/var/lib/aislesight/policies

  tracker-1:
    <<: *service
    command: ["tracker", "--instance", "tracker-1"]
    depends_on:
      <<: *after-router
      policy-cache:
        condition: service_healthy

  tracker-2:
    <<: *service
    command: ["tracker", "--instance", "tracker-2"]
    depends_on:
      <<: *after-router
      policy-cache:
        condition: service_healthy

  gateway:
    <<: *service
    command: ["gateway", "--instance", "gateway", "--http-host", "0.0.0.0", "--http-port", "8000"]
    ports: ["8000:8000"]

  simulator:
    <<: *service
    profiles: ["demo"]
    command: ["simulate", "--layout", "/usr/share/aislesight/layouts/paper.json",
              "--workers", "3"]
    depends_on:
      <<: *after-router
      tracker-1:
        condition: service_healthy

volumes:
  policies:
