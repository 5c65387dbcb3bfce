# One image with the `buoy` binary; every role (replay, learner, actor, eval, distill) is a
# subcommand. Build from the repository root:
#   docker build -f deploy/Dockerfile -t buoy .
# Works with the classic builder and with BuildKit. A source change rebuilds only the
# workspace's own crates: the dependencies are compiled in a layer keyed on the manifests.
FROM rust:1.95-bookworm AS toolchain
WORKDIR /src

# The dependency plan: every Cargo.toml and Cargo.lock with empty targets. This stage reruns
# on any change, but its output only changes with the manifests.
FROM toolchain AS plan
COPY . .
RUN sh deploy/cargo-skeleton.sh . /plan

FROM toolchain AS build
COPY --from=plan /plan/ ./
RUN cargo build --release --locked --bin buoy
COPY . .
# The sources' timestamps may be older than the skeleton's build: touch them so cargo rebuilds
# the workspace crates instead of keeping the empty ones.
RUN find . -path ./target -prune -o -name '*.rs' -exec touch {} + \
    && cargo build --release --locked --bin buoy \
    && install -Dm755 target/release/buoy /out/buoy

FROM debian:bookworm-slim
# Every process runs as uid/gid 10001. The volume mount points exist in the image, owned by
# that user, so that Docker initialises named volumes with this ownership (a mount point the
# image lacks is created root-owned, and the learner could not write its run folder).
RUN groupadd --system --gid 10001 buoy \
    && useradd --system --uid 10001 --gid 10001 --create-home --home-dir /home/buoy buoy \
    && mkdir -p /data/replay /data/runs /config \
    && chown -R buoy:buoy /data
COPY --from=build /out/buoy /usr/local/bin/buoy
COPY deploy/config/buoy.toml /config/buoy.toml
ENV BUOY_CONFIG=/config/buoy.toml RUST_LOG=info
USER 10001:10001
WORKDIR /data
ENTRYPOINT ["buoy"]
CMD ["--help"]
