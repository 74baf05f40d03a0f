# The service as containers: the API, the workers, and optionally a Ray head, sharing ./runs
# (artifacts, logs and the SQLite file). Untested here (no Docker engine on the development
# machines); see docs/service.md. `LBW_API_TOKEN=<a secret> docker compose up` runs api + worker
# (the API binds every interface of its container, so `lbw serve` needs the token; compose says
# so and stops when it is unset); with Ray:
#   LBW_API_TOKEN=<a secret> RAY_AUTH_TOKEN=<another> LBW_EXECUTOR=ray LBW_RAY_ADDRESS=ray-head:6379 \
#     docker compose --profile ray up
# Ray (2.61+) refuses a cluster without a token; the head and the worker get the same one from
# RAY_AUTH_TOKEN. Its port is never published here all the same; keep it so.
x-lbw: &lbw
  build:
    context: .
    args:
      EXTRAS: ${LBW_EXTRAS:-ray}
  image: lbw-lab
  volumes:
    - ./runs:/app/runs
  environment: &env
    LBW_RUNS_DIR: /app/runs
    LBW_API_TOKEN: ${LBW_API_TOKEN:?set LBW_API_TOKEN to a secret of your choice; the API refuses to bind 0.0.0.0 without it}
    LBW_EXECUTOR: ${LBW_EXECUTOR:-local}
    LBW_RAY_ADDRESS: ${LBW_RAY_ADDRESS:-}
    RAY_AUTH_TOKEN: ${RAY_AUTH_TOKEN:-}

services:
  api:
    <<: *lbw
    command: ["lbw", "serve", "--host", "0.0.0.0", "--workers", "0"]
    ports:
      - "127.0.0.1:8000:8000"
  worker:
    <<: *lbw
    command: ["python", "-m", "backend.worker"]
    environment:
      <<: *env
      LBW_WORKERS: ${LBW_WORKERS:-2}
    depends_on:
      - api
  ray-head:
    <<: *lbw
    profiles: ["ray"]
    environment:
      <<: *env
      RAY_AUTH_TOKEN: ${RAY_AUTH_TOKEN:?set RAY_AUTH_TOKEN to a secret for the Ray profile (e.g. ray get-auth-token --generate)}
    command: ["ray", "start", "--head", "--port=6379", "--num-cpus=${LBW_WORKERS:-2}", "--block"]
    shm_size: 2gb
