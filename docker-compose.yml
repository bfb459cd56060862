# SLAMuZero on a Ray cluster in containers: a head, scalable workers, Redis for the replay,
# Prometheus + Grafana for the dashboard's charts, and a one-shot training run.
#
#   printf 'RAY_AUTH_TOKEN=%s\nREDIS_PASSWORD=%s\nGRAFANA_ADMIN_PASSWORD=%s\n' \
#     "$(openssl rand -hex 32)" "$(openssl rand -hex 24)" "$(openssl rand -hex 16)" > .env
#   docker compose build
#   docker compose up -d --scale ray-worker=3          # the cluster (train starts once it is healthy)
#   docker compose logs -f train
#   open http://127.0.0.1:8265   (Ray dashboard: paste the token from .env)   http://127.0.0.1:3000 (Grafana)
#
# Security: every published port is bound to 127.0.0.1 (reach it from elsewhere through SSH), Ray's
# token auth is on with one token from .env for every node and the driver, and Redis needs a password
# and is not published at all. Works with docker compose v2 and Debian's docker-compose 1.29.
version: "3.8"

x-ray-node: &ray-node
  image: slamuzero:cpu
  build:
    context: .
    dockerfile: deploy/docker/Dockerfile
  shm_size: 4gb            # Ray's object store lives in /dev/shm; Docker's 64 MB default would spill
  environment: &ray-env
    RAY_AUTH_MODE: token
    RAY_AUTH_TOKEN: ${RAY_AUTH_TOKEN:?set RAY_AUTH_TOKEN in .env (openssl rand -hex 32)}
    # The replay shard actors run on the Ray nodes and read the Redis password here.
    SLAMUZERO_REDIS_PASSWORD: ${REDIS_PASSWORD:?set REDIS_PASSWORD in .env}
  restart: unless-stopped

services:
  ray-head:
    <<: *ray-node
    hostname: ray-head
    # --num-cpus=1 + the learner resource: the learner actor lands here, rollout workers on ray-worker.
    # The dashboard listens on the container's interfaces so that the port mapping below can reach it;
    # the mapping publishes it on the host's loopback only.
    command: >-
      ray start --head --block --port=6379 --ray-client-server-port=10001
      --dashboard-host=0.0.0.0 --dashboard-port=8265 --metrics-export-port=8080
      --num-cpus=1 --resources='{"learner": 1}' --disable-usage-stats
    environment:
      <<: *ray-env
      # Dashboard charts: Grafana as the head reaches it, as the browser reaches it, and Prometheus.
      RAY_GRAFANA_HOST: http://grafana:3000
      RAY_GRAFANA_IFRAME_HOST: http://127.0.0.1:3000
      RAY_PROMETHEUS_HOST: http://prometheus:9090
    volumes:
      # Only the head shares /tmp/ray (service-discovery file, Ray's Grafana dashboards): a worker
      # node uses the head's session name, so a shared /tmp/ray would mix the nodes' sockets.
      - ray-tmp:/tmp/ray
    ports:
      - "127.0.0.1:8265:8265"     # dashboard
      - "127.0.0.1:10001:10001"   # Ray client (ray://127.0.0.1:10001)
    healthcheck:
      # /api/gcs_healthz is the one dashboard route Ray serves without the token.
      test: ["CMD", "python", "-c", "import urllib.request as u; u.urlopen('http://127.0.0.1:8265/api/gcs_healthz', timeout=5)"]
      interval: 10s
      timeout: 8s
      retries: 5
      start_period: 30s

  ray-worker:
    <<: *ray-node
    # No container_name and no host ports: `--scale ray-worker=N` starts N of these.
    command: >-
      ray start --address=ray-head:6379 --block --metrics-export-port=8080
      --resources='{"rollout": 4}' --disable-usage-stats
    depends_on:
      ray-head:
        condition: service_healthy
    healthcheck:
      # The node's dashboard agent answers this route without the token while its raylet is alive.
      test: ["CMD", "python", "-c", "import urllib.request as u; u.urlopen('http://127.0.0.1:52365/api/local_raylet_healthz', timeout=5)"]
      interval: 10s
      timeout: 8s
      retries: 5
      start_period: 30s

  redis:
    image: redis:7-alpine
    # AOF with fsync every second: a restarted replay shard reloads every segment it acknowledged.
    # Port 6380, not 6379: keeps it apart from Ray's GCS port and from a host redis.
    command: >-
      sh -c 'exec redis-server --port 6380 --appendonly yes --appendfsync everysec
      --dir /data --requirepass "$$REDIS_PASSWORD"'
    environment:
      REDIS_PASSWORD: ${REDIS_PASSWORD:?set REDIS_PASSWORD in .env}
    volumes:
      - redis-data:/data
    healthcheck:
      test: ["CMD-SHELL", "redis-cli -p 6380 -a \"$$REDIS_PASSWORD\" --no-auth-warning ping | grep -q PONG"]
      interval: 5s
      timeout: 3s
      retries: 10
    restart: unless-stopped

  prometheus:
    image: prom/prometheus:v2.53.0
    # Scrapes every Ray node through the service-discovery file the head writes into /tmp/ray.
    command:
      - --config.file=/etc/prometheus/prometheus.yml
      - --storage.tsdb.path=/prometheus
      - --web.listen-address=0.0.0.0:9090
    volumes:
      - ./deploy/cluster/prometheus.yml:/etc/prometheus/prometheus.yml:ro
      - ray-tmp:/tmp/ray:ro
      - prometheus-data:/prometheus
    ports:
      - "127.0.0.1:9090:9090"
    depends_on:
      ray-head:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "wget", "-q", "-O", "/dev/null", "http://127.0.0.1:9090/-/ready"]
      interval: 10s
      timeout: 5s
      retries: 5
    restart: unless-stopped

  grafana:
    image: grafana/grafana-oss:11.1.0
    environment:
      # Embedded in the Ray dashboard's Metrics tab: allow iframes and anonymous read-only viewing.
      GF_SECURITY_ALLOW_EMBEDDING: "true"
      GF_AUTH_ANONYMOUS_ENABLED: "true"
      GF_AUTH_ANONYMOUS_ORG_ROLE: Viewer
      GF_SECURITY_ADMIN_PASSWORD: ${GRAFANA_ADMIN_PASSWORD:?set GRAFANA_ADMIN_PASSWORD in .env}
      GF_USERS_ALLOW_SIGN_UP: "false"
      GF_PATHS_PROVISIONING: /etc/grafana/provisioning
    volumes:
      - ./deploy/grafana/provisioning:/etc/grafana/provisioning:ro
      - ./deploy/grafana/dashboards:/var/lib/grafana/dashboards/slamuzero:ro
      - ray-tmp:/tmp/ray:ro     # Ray's own dashboards (session_latest/metrics/grafana/dashboards)
    ports:
      - "127.0.0.1:3000:3000"
    depends_on:
      prometheus:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "wget", "-q", "-O", "/dev/null", "http://127.0.0.1:3000/api/health"]
      interval: 10s
      timeout: 5s
      retries: 5
    restart: unless-stopped

  train:
    image: slamuzero:cpu
    # One-shot driver: joins the cluster and trains configs/local.yaml with, by overrides only, the
    # replay on this file's Redis and placement by custom resources (learner on ray-head, rollout
    # workers on ray-worker containers, 4 each: scale them and raise actors.num_workers together).
    # Checkpoints and logs go to the `runs` volume (docker compose cp train:/home/ray/runs/compose .).
    command: >-
      slamuzero train --address ray-head:6379 --config configs/local.yaml
      --run-dir /home/ray/runs/compose run.name=compose
      replay.backend=redis replay.redis_host=redis replay.redis_port=6380 replay.run_name=compose
      replay.redis_password_env=SLAMUZERO_REDIS_PASSWORD
      actors.resources.rollout=1 run.learner.resources.learner=1
    environment:
      RAY_AUTH_MODE: token
      RAY_AUTH_TOKEN: ${RAY_AUTH_TOKEN:?set RAY_AUTH_TOKEN in .env (openssl rand -hex 32)}
      SLAMUZERO_REDIS_PASSWORD: ${REDIS_PASSWORD:?set REDIS_PASSWORD in .env}
    volumes:
      - runs:/home/ray/runs
    depends_on:
      ray-head:
        condition: service_healthy
      ray-worker:
        condition: service_healthy
      redis:
        condition: service_healthy
    restart: "no"

volumes:
  ray-tmp:
  redis-data:
  prometheus-data:
  runs:
