# A mapserver image: Debian 12 with the project's packages, built from this source tree.
# Written for deployments that run containers; not built or run on the project's own machines
# (they have no container daemon), so treat it as documentation checked by reading, and build
# it once where Docker or Podman runs:  docker build -f deploy/cluster/Dockerfile -t mapserver .
FROM debian:bookworm
WORKDIR /src
COPY deploy/install-deps.sh deploy/install-deps.sh
RUN bash deploy/install-deps.sh && rm -rf /var/lib/apt/lists/*
COPY . .
RUN cmake --preset release && cmake --build --preset release --target mapserver mapctl \
    && install -m 755 build/bin/mapserver build/bin/mapctl /usr/local/bin/
# gRPC and HTTP; the configuration comes from a mounted /etc/mapserver/node.json.
EXPOSE 50051 8080
ENTRYPOINT ["/usr/local/bin/mapserver", "--config", "/etc/mapserver/node.json"]
