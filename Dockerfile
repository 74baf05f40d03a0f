# One image for the api, worker and (with EXTRAS=ray) ray-head services of docker-compose.yml.
# Untested here: no Docker engine runs on the development machines (see docs/service.md).
FROM python:3.11-slim
# Where pip finds a CPU build of torch==2.13.0 (constraints.txt), if the default index has none.
ARG PIP_EXTRA_INDEX_URL=""
ARG EXTRAS=""
ENV PIP_EXTRA_INDEX_URL=${PIP_EXTRA_INDEX_URL} PIP_NO_CACHE_DIR=1 LBW_RUNS_DIR=/app/runs PYTHONUNBUFFERED=1
WORKDIR /app
COPY . .
RUN pip install -c constraints.txt ".${EXTRAS:+[$EXTRAS]}"
EXPOSE 8000
# binds every interface of the container, so it needs LBW_API_TOKEN: docker run -e LBW_API_TOKEN=<secret> ...
CMD ["lbw", "serve", "--host", "0.0.0.0"]
