# Three NATS JetStream servers and three mapserver nodes, for hosts that run containers
# (docker compose -f deploy/cluster/compose.yaml up). Not run on the project's machines (no
# container daemon there): deploy/cluster/run-local.sh starts the same cluster as processes.
# Each node reads ./node-<i>.json (deploy/cluster/systemd/node.json.example, with
# jetstream_url "nats://nats-1:4222,nats://nats-2:4222,nats://nats-3:4222").
x-nats: &nats
  image: nats:2.9
  restart: always
x-node: &node
  build: {context: ../.., dockerfile: deploy/cluster/Dockerfile}
  restart: always  # a node that lost a map's lease with unflushed frames exits (75) to rejoin
  depends_on: [nats-1, nats-2, nats-3]
services:
  nats-1:
    <<: *nats
    command: ["-js", "-sd", "/data", "--server_name", "n1", "--cluster_name", "mapserver",
              "--cluster", "nats://0.0.0.0:6222", "--routes", "nats://nats-2:6222,nats://nats-3:6222"]
    volumes: ["nats-1:/data"]
  nats-2:
    <<: *nats
    command: ["-js", "-sd", "/data", "--server_name", "n2", "--cluster_name", "mapserver",
              "--cluster", "nats://0.0.0.0:6222", "--routes", "nats://nats-1:6222,nats://nats-3:6222"]
    volumes: ["nats-2:/data"]
  nats-3:
    <<: *nats
    command: ["-js", "-sd", "/data", "--server_name", "n3", "--cluster_name", "mapserver",
              "--cluster", "nats://0.0.0.0:6222", "--routes", "nats://nats-1:6222,nats://nats-2:6222"]
    volumes: ["nats-3:/data"]
  node-1:
    <<: *node
    ports: ["50051:50051", "8080:8080"]
    volumes: ["./node-1.json:/etc/mapserver/node.json:ro", "node-1:/var/lib/mapserver"]
  node-2:
    <<: *node
    ports: ["50052:50051", "8081:8080"]
    volumes: ["./node-2.json:/etc/mapserver/node.json:ro", "node-2:/var/lib/mapserver"]
  node-3:
    <<: *node
    ports: ["50053:50051", "8082:8080"]
    volumes: ["./node-3.json:/etc/mapserver/node.json:ro", "node-3:/var/lib/mapserver"]
volumes:
  nats-1: {}
  nats-2: {}
  nats-3: {}
  node-1: {}
  node-2: {}
  node-3: {}
