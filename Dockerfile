# One image for both daemons; docker-compose.yml runs it twice (master, slave).
# Stage 1 builds the wheel with the compiled kernels (common/_plant.c, common/_ctc.c):
# the slim image has no C compiler, and without them the same code runs in Python, slower.
FROM python:3.11 AS build
WORKDIR /src
COPY pyproject.toml setup.py README.md ./
COPY common ./common
COPY master ./master
COPY slave ./slave
RUN pip wheel --no-cache-dir --wheel-dir /wheels . \
    && python -c "import sys, zipfile, glob; n = zipfile.ZipFile(glob.glob('/wheels/omni_teleop-*.whl')[0]).namelist(); sys.exit(0 if any('_ctc' in x for x in n) and any('_plant' in x for x in n) else 'compiled kernels missing from the wheel')"

FROM python:3.11-slim
WORKDIR /app
COPY --from=build /wheels /wheels
RUN pip install --no-cache-dir /wheels/*.whl && rm -rf /wheels && mkdir -p /out
COPY config ./config
# SIGTERM stops a daemon cleanly: zero torque, device off, trace and summary written
STOPSIGNAL SIGTERM
CMD ["teleop-slave", "--help"]
