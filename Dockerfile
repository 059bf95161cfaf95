# The README's steps, `make venv` then `make demo` / `make test`, on a pinned Python image; the
# package versions are those of constraints.txt, which `make venv` installs everywhere.
#   docker build -t granflow .
#   docker run --rm --user "$(id -u):$(id -g)" -v "$PWD/out:/app/out" granflow   # main demo
#   docker run --rm granflow make test
#   docker run --rm granflow .venv/bin/granflow steady --depth 9.89 --json
# --user makes the files written into the mounted out/ the host user's; the image works for any
# uid (its JIT cache is shared and writable).  `make docker-check` builds the image and runs the
# main demo and the tests in it.  x86_64 only: dolfinx-solver-real is published for linux x86_64.
FROM python:3.12.1-bookworm@sha256:0ca7e92b1ed169c62683b131f49830fa198a2b9829e4741589bed83656ea7434

# EGL and Mesa's software renderer, which pyvista's VTK loads even headless; gcc and make are in the
# image (FFCx compiles the forms with the C compiler at run time)
RUN apt-get update \
    && apt-get install -y --no-install-recommends libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri \
    && rm -rf /var/lib/apt/lists/*

RUN useradd --create-home --uid 1000 granflow
WORKDIR /app
RUN chown granflow:granflow /app
USER granflow
# the form compiler's cache and the walk table inside /app, shared by every uid that runs it
ENV XDG_CACHE_HOME=/app/.cache MPLCONFIGDIR=/app/.cache/matplotlib

COPY --chown=granflow:granflow . .
RUN make venv
# compile every form a command uses (steady, time stepping, stability, atlas) into the cache,
# so that a container computes at once
RUN .venv/bin/granflow steady --depth 9.89 --cells 40 --json > /dev/null \
    && .venv/bin/granflow transient --holdup 3 --from rest --t-final 1 --cells 20 > /dev/null \
    && .venv/bin/granflow stability --depth 9.89 --cells 40 > /dev/null \
    && .venv/bin/granflow stability --depth 9.89 --cells 40 --relax 10 > /dev/null \
    && .venv/bin/granflow atlas --from 14.95 --to 15.05 --cells 30 --seeds 1 --out /tmp/atlas \
       > /dev/null \
    && rm -rf /tmp/atlas && mkdir -p out && chmod -R a+rwX /app/.cache out
CMD ["make", "demo"]
