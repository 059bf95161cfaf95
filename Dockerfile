# The README's steps, `make venv` then `make demo` / `make test`, on a pinned Python image; the
# package versions are those of constraints.txt, which `make venv` installs everywhere.
#   docker build -t granflow .
#   docker run --rm -v "$PWD/out:/app/out" granflow       # main demo (out/ writable by uid 1000)
#   docker run --rm granflow make test
#   docker run --rm granflow .venv/bin/granflow steady --depth 9.89 --json
# x86_64 only: dolfinx-solver-real is published for linux x86_64.
FROM python:3.12.1-bookworm

# EGL and Mesa's software renderer for pyvista's off-screen pictures; gcc and make are in the
# image (FFCx compiles the forms with the C compiler at run time)
RUN apt-get update \
    && apt-get install -y --no-install-recommends libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri \
    && rm -rf /var/lib/apt/lists/*

RUN useradd --create-home --uid 1000 granflow
WORKDIR /app
RUN chown granflow:granflow /app
USER granflow

COPY --chown=granflow:granflow . .
RUN make venv
# warm the JIT cache (~/.cache/fenics) with one tiny solve, so a container does not compile first
RUN .venv/bin/granflow steady --depth 9.89 --cells 40 --json > /dev/null
CMD ["make", "demo"]
