# One image for both daemons; docker-compose.yml runs it twice (master, slave).
# Stage 1 builds the wheel with the compiled kernels (common/model/_plant.c, _wire.c, _tracefmt.c)
# and the loop's modules compiled by mypyc (a build requirement, setup.py): the slim image has
# no C compiler, and without them the same code runs in Python, slower.
FROM python:3.11 AS build
WORKDIR /src
COPY pyproject.toml ./
# the dependencies first, in a layer of their own: a change to the sources (setup.py included)
# does not fetch them again
RUN python -c "import tomllib; print('\n'.join(tomllib.load(open('pyproject.toml', 'rb'))['project']['dependencies']))" \
        > /tmp/requirements.txt \
    && pip wheel --no-cache-dir --wheel-dir /wheels -r /tmp/requirements.txt
COPY setup.py README.md ./
COPY common ./common
COPY master ./master
COPY slave ./slave
# the shipped configs, which the wheel carries as package data (common/settings/config is a
# link to them): a console script finds its defaults from any directory
COPY config ./config
RUN pip wheel --no-cache-dir --no-deps --wheel-dir /wheels . \
    && python -c "import sys, zipfile, glob; n = zipfile.ZipFile(glob.glob('/wheels/omni_teleop-*.whl')[0]).namelist(); sys.exit(0 if all(any(k in x for x in n) for k in ('model/_plant', 'model/_wire', 'model/_tracefmt', 'common/_loop__mypyc', 'model/_compiled.json', 'settings/config/master.yaml', 'settings/config/scenarios/paper.yaml')) else 'compiled kernels, loop modules or shipped configs missing from the wheel')"

FROM python:3.11-slim
WORKDIR /app
COPY --from=build /wheels /wheels
RUN pip install --no-cache-dir /wheels/*.whl && rm -rf /wheels && mkdir -p /out
COPY config ./config
# SIGTERM stops a daemon cleanly: zero torque, device off, trace and summary written
STOPSIGNAL SIGTERM
CMD ["teleop-slave", "--help"]
