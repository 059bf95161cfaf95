# The same steps as the README: `make test` / `make demo` on a python:3.12 base.
#   docker build -t granflow .
#   docker run --rm -v "$PWD/out:/app/out" granflow            # main demo, results in ./out
#   docker run --rm granflow make test                          # test suite
#   docker run --rm granflow .venv/bin/granflow steady --depth 9.89 --json
FROM python:3.12
WORKDIR /app
COPY . .
RUN make venv
CMD ["make", "demo"]
