# One image with the `buoy` binary; every role (replay, learner, actor, eval, distill) is a
# subcommand. Build from the repository root:
#   docker build -f deploy/Dockerfile -t buoy .
FROM rust:1.95-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo build --release --locked --bin buoy \
    && install -Dm755 target/release/buoy /out/buoy

FROM debian:bookworm-slim
# grpc_health_probe-style checks go through `buoy health` (the gRPC health service).
RUN useradd --system --uid 10001 --create-home --home-dir /home/buoy buoy \
    && mkdir -p /data /config \
    && chown buoy:buoy /data
COPY --from=build /out/buoy /usr/local/bin/buoy
COPY deploy/config/buoy.toml /config/buoy.toml
ENV BUOY_CONFIG=/config/buoy.toml RUST_LOG=info
USER buoy
WORKDIR /data
ENTRYPOINT ["buoy"]
CMD ["--help"]
