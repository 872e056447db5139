# docker compose up: the service on :8000 with a read-only root filesystem, as in production.
services:
  grasp:
    build: .
    image: ugnet-grasp:0.1.0
    ports: ["8000:8000"]
    environment:
      GRASP_INTRA_OP_THREADS: "2"
    read_only: true
    tmpfs: [/tmp]
    cpus: 2
