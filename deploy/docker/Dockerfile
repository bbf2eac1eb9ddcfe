# One multi-stage file, one target per role: router, sim, perception, control, vehicle_io, mission.
# Each target holds only its role's dependencies (deploy/docker/requirements-<role>.txt, pinned to
# constraints.txt) in /opt/venv plus the project itself (installed --no-deps); nothing else.
#
#   podman build -f deploy/docker/Dockerfile --target perception -t skyservo/perception .
#   docker build -f deploy/docker/Dockerfile --target perception --build-arg BASE_IMAGE=... .
#
# BASE_IMAGE: any Debian-like image with python3 (3.11) and its venv module: python:3.11-slim by
# default; where no registry answers, a debootstrap image (deploy/compose/prepare_host.sh).
ARG BASE_IMAGE=python:3.11-slim

FROM ${BASE_IMAGE} AS python
ENV PYTHONUNBUFFERED=1 PYTHONDONTWRITEBYTECODE=1 PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_NO_CACHE_DIR=1 \
    PATH=/opt/venv/bin:$PATH \
    OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 OMP_WAIT_POLICY=PASSIVE

# --- build stages: one venv per set of dependencies ------------------------------------------------
FROM python AS deps
ARG PIP_INDEX_URL=https://pypi.org/simple
# certs/ca.crt exists only where the build host needs an extra CA for the index (see certs/README.md)
COPY deploy/docker/certs/ /tmp/certs/
COPY constraints.txt deploy/docker/requirements-*.txt /tmp/req/
ENV PIP_INDEX_URL=${PIP_INDEX_URL}
RUN python3 -m venv /opt/venv \
 && if [ -f /tmp/certs/ca.crt ]; then export PIP_CERT=/tmp/certs/ca.crt; fi \
 && pip install -q -c /tmp/req/constraints.txt -r /tmp/req/requirements-base.txt

FROM deps AS deps-perception
RUN if [ -f /tmp/certs/ca.crt ]; then export PIP_CERT=/tmp/certs/ca.crt; fi \
 && pip install -q -c /tmp/req/constraints.txt -r /tmp/req/requirements-perception.txt

FROM deps AS deps-sim
RUN if [ -f /tmp/certs/ca.crt ]; then export PIP_CERT=/tmp/certs/ca.crt; fi \
 && pip install -q -c /tmp/req/constraints.txt -r /tmp/req/requirements-sim.txt

FROM deps AS deps-mission
RUN if [ -f /tmp/certs/ca.crt ]; then export PIP_CERT=/tmp/certs/ca.crt; fi \
 && pip install -q -c /tmp/req/constraints.txt -r /tmp/req/requirements-mission.txt

# the project as a wheel (code only: every role gets the same one)
FROM deps AS wheel
COPY pyproject.toml /src/
COPY common /src/common
COPY services /src/services
COPY sim_bridge /src/sim_bridge
COPY deploy /src/deploy
RUN if [ -f /tmp/certs/ca.crt ]; then export PIP_CERT=/tmp/certs/ca.crt; fi \
 && pip wheel -q --no-deps -w /wheels /src

# --- runtime: what every role shares ------------------------------------------------------------------
FROM python AS runtime
WORKDIR /app
# relative paths in the config (perception.model_path) resolve from /app (the camera's example calibration
# comes with the wheel, in services/vehicle_io/calibration/);
# the compose stack mounts scenes/ and its settings; out/ is where a flight's files go
COPY scenes /app/scenes
# Credentials are mounted at run time (compose secrets under /run/secrets), never built in.
# Every role runs as this unprivileged user: uid/gid 10001, no host account's, so a mounted out/ and
# the secrets must be its (compose_test.sh chowns them; compose's `user:` can pick another uid).
# Only /out and its home are its own; the code and the venv stay root's, read-only to it.
RUN useradd --uid 10001 --user-group --create-home --home-dir /home/skyservo \
      --shell /usr/sbin/nologin skyservo \
 && mkdir -p /etc/skyservo /out && chown skyservo:skyservo /out
# matplotlib's cache must not depend on HOME (another uid through compose's `user:` has none)
ENV HOME=/home/skyservo MPLCONFIGDIR=/tmp/matplotlib

FROM runtime AS router
COPY --from=deps /opt/venv /opt/venv
COPY --from=wheel /wheels /tmp/wheels
RUN pip install -q --no-deps /tmp/wheels/*.whl && rm -rf /tmp/wheels
EXPOSE 7447
USER 10001:10001
CMD ["python", "-m", "deploy.stack.router", "--listen", "tcp/0.0.0.0:7447"]

FROM runtime AS control
COPY --from=deps /opt/venv /opt/venv
COPY --from=wheel /wheels /tmp/wheels
RUN pip install -q --no-deps /tmp/wheels/*.whl && rm -rf /tmp/wheels
USER 10001:10001
CMD ["python", "-m", "services.control"]

FROM runtime AS vehicle_io
COPY --from=deps /opt/venv /opt/venv
COPY --from=wheel /wheels /tmp/wheels
RUN pip install -q --no-deps /tmp/wheels/*.whl && rm -rf /tmp/wheels
USER 10001:10001
CMD ["python", "-m", "services.vehicle_io"]

FROM runtime AS perception
COPY --from=deps-perception /opt/venv /opt/venv
COPY --from=wheel /wheels /tmp/wheels
RUN pip install -q --no-deps /tmp/wheels/*.whl && rm -rf /tmp/wheels
# the network the learned backend runs (ONNX Runtime; the .pt checkpoint is for training only)
COPY models/boc_saliency.onnx /app/models/boc_saliency.onnx
USER 10001:10001
CMD ["python", "-m", "services.perception"]

FROM runtime AS sim
COPY --from=deps-sim /opt/venv /opt/venv
COPY --from=wheel /wheels /tmp/wheels
RUN pip install -q --no-deps /tmp/wheels/*.whl && rm -rf /tmp/wheels
USER 10001:10001
CMD ["python", "-m", "sim_bridge", "--out", "/out"]

FROM runtime AS mission
COPY --from=deps-mission /opt/venv /opt/venv
COPY --from=wheel /wheels /tmp/wheels
RUN pip install -q --no-deps /tmp/wheels/*.whl && rm -rf /tmp/wheels
USER 10001:10001
CMD ["skyservo", "mission", "--scene", "/app/scenes/default.yaml", "--out", "/out"]
