#!/usr/bin/env bash
# deploy/compose-test.sh: brings deploy/compose.yaml up, as committed, on this machine's real
# Docker engine and proves the deployment works: every service healthy, the learner training
# and both actors acting on its policies, Prometheus scraping every buoy target, TensorBoard
# serving the learner's scalars; then faults: an actor's process killed from the host (Docker
# restarts it and it reports again), the replay container restarted (it restores its
# checkpoint and learner and actors reconnect), `down` and `up` with volumes kept (the learner
# resumes and its versions keep rising). Exit 0 only when all of it holds; the last line of
# stdout is one JSON object of figures.
#
# For a Debian machine with root and the package registries but no image registry: it
# installs what it lacks (docker.io, docker-compose, debootstrap), starts dockerd when no
# daemon answers (and stops it at the end), and where an image cannot be pulled it makes it:
# debian:bookworm-slim from Debian packages, the Dockerfile's builder image (that base plus
# this machine's Rust toolchain) and stand-ins for the Prometheus and TensorBoard images.
# Everything it made (containers, network, volumes, images and tags) is removed at the end,
# also when a check fails. All traffic stays on this machine: between the containers on the
# project's own network and to ports published on 127.0.0.1.
#
# Usage: deploy/compose-test.sh            (from anywhere; about 10-15 min on 2 cores)
#   BUOY_COMPOSE_TEST_KEEP_IMAGES=1 keeps the images it made, for reruns while developing.
set -Eeuo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$ROOT"
COMPOSE_FILE=deploy/compose.yaml
DOCKERFILE=deploy/Dockerfile
PROJECT="buoyct$$$RANDOM"
IMAGE="buoy-compose-test:$PROJECT"
WORK=$(mktemp -d /tmp/buoy-compose-test.XXXXXX)
T0_MS=$(($(date +%s%N) / 1000000))
FIGS=()
MADE_TAGS=()
IMAGES_BEFORE=""
DOCKERD_PID=""
PROJECT_UP=""
STAGE="start"

ms() { echo $(($(date +%s%N) / 1000000)); }
secs_since() { awk -v a="$1" -v b="$(ms)" 'BEGIN { printf "%.1f", (b - a) / 1000 }'; }
log() { printf '[compose-test %6ss] %s\n' "$(secs_since "$T0_MS")" "$*" >&2; }
# fig KEY VALUE: a figure for the JSON line (VALUE is JSON: a number, a quoted string, ...).
fig() { FIGS+=("\"$1\": $2"); }
json_line() {
  local IFS=,
  printf '{%s}\n' "${FIGS[*]}"
}

fail() {
  log "FAILED at $STAGE: $*"
  fig ok false
  fig failed_stage "\"$STAGE\""
  fig failure "$(printf '%s' "$*" | jq -Rs .)"
  exit 1
}

# compose SECONDS ARGS...: this project's compose command, bounded in time.
compose() {
  local limit=$1
  shift
  timeout "$limit" "${COMPOSE[@]}" -p "$PROJECT" -f "$COMPOSE_FILE" "$@"
}
cid() { compose 60 ps -q "$1" 2>/dev/null | head -n1; }

cleanup() {
  local rc=$?
  set +e
  trap - ERR
  if [ -n "$PROJECT_UP" ]; then
    if [ "$rc" -ne 0 ]; then
      log "logs of the failed run (last 30 lines per service):"
      compose 60 logs --no-color --tail 30 >&2 2>&1
    fi
    log "tearing down project $PROJECT (containers, network, volumes)"
    compose 180 down -v --remove-orphans -t 10 >/dev/null 2>&1
  fi
  if [ -z "${BUOY_COMPOSE_TEST_KEEP_IMAGES:-}" ]; then
    for t in "$IMAGE" "${MADE_TAGS[@]}"; do
      docker image inspect "$t" >/dev/null 2>&1 && docker rmi "$t" >/dev/null 2>&1
    done
    # Untagged images left by the builds (earlier stages of multi-stage builds): only those
    # that did not exist before this run.
    if [ -n "$IMAGES_BEFORE" ]; then
      for _ in 1 2 3; do
        comm -13 "$IMAGES_BEFORE" <(docker images -aq --no-trunc | sort -u) \
          | xargs -r docker rmi >/dev/null 2>&1
      done
    fi
  fi
  if [ -n "$DOCKERD_PID" ]; then
    log "stopping the dockerd this script started"
    kill -TERM "$DOCKERD_PID" 2>/dev/null
    for _ in $(seq 60); do kill -0 "$DOCKERD_PID" 2>/dev/null || break; sleep 0.5; done
  fi
  rm -rf "$WORK"
  fig wall_s "$(secs_since "$T0_MS")"
  [ "$rc" -eq 0 ] && fig ok true
  json_line
  exit "$rc"
}
trap cleanup EXIT
trap 'exit 130' INT TERM
trap 'fail "command failed (line $LINENO): $BASH_COMMAND"' ERR

# wait_for SECONDS WHAT COMMAND...: polls COMMAND every 2 s; WAITED_S is how long it took.
wait_for() {
  local limit=$1 what=$2
  shift 2
  local start
  start=$(ms)
  until "$@"; do
    if (($(ms) - start > limit * 1000)); then
      fail "$what: not within ${limit} s"
    fi
    sleep 2
  done
  WAITED_S=$(secs_since "$start")
  log "$what (${WAITED_S} s)"
}

# ---------------------------------------------------------------------------------------
STAGE="tools"
[ "$(id -u)" -eq 0 ] || fail "run as root (it installs packages and may start dockerd)"
APT_UPDATED=""
apt_install() {
  [ -n "$APT_UPDATED" ] || { timeout 300 apt-get update -qq >&2 && APT_UPDATED=1; }
  DEBIAN_FRONTEND=noninteractive timeout 600 apt-get install -y -qq --no-install-recommends "$@" >&2
}
missing=()
command -v dockerd >/dev/null || missing+=(docker.io)
command -v jq >/dev/null || missing+=(jq)
command -v curl >/dev/null || missing+=(curl ca-certificates)
command -v python3 >/dev/null || missing+=(python3)
if [ ${#missing[@]} -gt 0 ]; then
  log "installing ${missing[*]}"
  apt_install "${missing[@]}"
fi
if ! docker info >/dev/null 2>&1; then
  log "no Docker daemon answers: starting dockerd"
  dockerd >"$WORK/dockerd.log" 2>&1 &
  DOCKERD_PID=$!
  wait_for 60 "dockerd answers" docker info
fi
if docker compose version >/dev/null 2>&1; then
  COMPOSE=(docker compose)
else
  command -v docker-compose >/dev/null || { log "installing docker-compose"; apt_install docker-compose; }
  COMPOSE=(docker-compose)
fi
fig docker_server "\"$(docker version -f '{{.Server.Version}}')\""
fig compose "\"$("${COMPOSE[@]}" version --short 2>/dev/null || echo unknown)\""
IMAGES_BEFORE="$WORK/images-before"
docker images -aq --no-trunc | sort -u >"$IMAGES_BEFORE"
# The classic builder works on every engine version; BuildKit would keep a cache of its own.
export DOCKER_BUILDKIT=0 COMPOSE_DOCKER_CLI_BUILD=0

# ---------------------------------------------------------------------------------------
STAGE="images"
HOST_CA=/etc/ssl/certs/ca-certificates.crt
[ -f "$HOST_CA" ] || apt_install ca-certificates
STANDIN_T0=$(ms)
PULLED=()
STOOD_IN=()

debian_mirror() {
  local m
  m=$(sed -n 's/^URIs: *\(http[^ ]*\/debian\)\/*$/\1/p' /etc/apt/sources.list.d/*.sources 2>/dev/null | head -n1)
  [ -n "$m" ] || m=$(awk '$1 == "deb" && $2 ~ /\/debian\/?$/ { print $2; exit }' /etc/apt/sources.list 2>/dev/null)
  echo "${m:-http://deb.debian.org/debian}"
}

# standin_build TAG DIR: builds DIR/Dockerfile as TAG (host network: the packages come from the
# registries), remembering the tag for the teardown.
standin_build() {
  timeout 900 docker build --network host -t "$1" "$2" >"$2.log" 2>&1 \
    || { tail -n 30 "$2.log" >&2; fail "building the stand-in $1 failed"; }
  MADE_TAGS+=("$1")
  STOOD_IN+=("$1")
}

make_debian() {
  command -v debootstrap >/dev/null || apt_install debootstrap
  local mirror
  mirror=$(debian_mirror)
  log "making $1 with debootstrap from $mirror (about 2 min)"
  timeout 900 debootstrap --variant=minbase bookworm "$WORK/rootfs" "$mirror" >"$WORK/debootstrap.log" 2>&1 \
    || { tail -n 20 "$WORK/debootstrap.log" >&2; fail "debootstrap failed"; }
  tar -C "$WORK/rootfs" -c . | docker import -c 'CMD ["bash"]' - "$1" >/dev/null
  rm -rf "$WORK/rootfs"
  MADE_TAGS+=("$1")
  STOOD_IN+=("$1")
}

make_rust_builder() {
  local dir="$WORK/builder" sysroot
  sysroot=$(rustc --print sysroot 2>/dev/null) || fail "no Rust toolchain on this machine to stand in for $1"
  log "making $1: debian:bookworm-slim + gcc + the Rust toolchain in $sysroot"
  mkdir -p "$dir/rust"
  for d in bin lib libexec etc; do
    [ -e "$sysroot/$d" ] && { cp -al "$sysroot/$d" "$dir/rust/" 2>/dev/null || cp -a "$sysroot/$d" "$dir/rust/"; }
  done
  cp "$HOST_CA" "$dir/host-ca.crt"
  cat >"$dir/Dockerfile" <<'EOF'
FROM debian:bookworm-slim
RUN apt-get update && apt-get install -y --no-install-recommends gcc libc6-dev \
    && rm -rf /var/lib/apt/lists/*
# The machine's CA bundle, where installing ca-certificates would not rewrite it.
COPY host-ca.crt /usr/local/share/host-ca.crt
COPY rust /usr/local/rust
ENV PATH=/usr/local/cargo/bin:/usr/local/rust/bin:$PATH CARGO_HOME=/usr/local/cargo \
    CARGO_HTTP_CAINFO=/usr/local/share/host-ca.crt SSL_CERT_FILE=/usr/local/share/host-ca.crt
EOF
  standin_build "$1" "$dir"
}

make_prometheus() {
  local dir="$WORK/prometheus"
  log "making $1 from Debian's prometheus package"
  mkdir -p "$dir"
  cat >"$dir/Dockerfile" <<'EOF'
FROM debian:bookworm-slim
RUN apt-get update && apt-get install -y --no-install-recommends prometheus \
    && rm -rf /var/lib/apt/lists/* && mkdir -p /prometheus && chown nobody:nogroup /prometheus
USER nobody
WORKDIR /prometheus
ENTRYPOINT ["/usr/bin/prometheus", "--storage.tsdb.path=/prometheus"]
CMD ["--config.file=/etc/prometheus/prometheus.yml"]
EOF
  standin_build "$1" "$dir"
}

make_tensorboard() {
  local dir="$WORK/tensorboard"
  log "making $1: Debian's python3 + tensorboard from PyPI"
  mkdir -p "$dir"
  cp "$HOST_CA" "$dir/host-ca.crt"
  cat >"$dir/Dockerfile" <<'EOF'
FROM debian:bookworm-slim
RUN apt-get update && apt-get install -y --no-install-recommends python3 python3-venv \
    && rm -rf /var/lib/apt/lists/*
COPY host-ca.crt /usr/local/share/host-ca.crt
RUN python3 -m venv /opt/tensorboard \
    && /opt/tensorboard/bin/pip install --no-cache-dir --quiet \
       --cert /usr/local/share/host-ca.crt tensorboard
ENV PATH=/opt/tensorboard/bin:$PATH
EOF
  standin_build "$1" "$dir"
}

# ensure_image IMAGE MAKER: uses IMAGE when present or pullable, else MAKER makes it.
ensure_image() {
  if docker image inspect "$1" >/dev/null 2>&1; then
    log "$1: present"
  elif timeout 120 docker pull -q "$1" >/dev/null 2>&1; then
    log "$1: pulled"
    PULLED+=("$1")
  else
    "$2" "$1"
  fi
}

BUILDER=$(awk 'toupper($1) == "FROM" && toupper($3) == "AS" && NR > 0 { print $2; exit }' "$DOCKERFILE")
RUNTIME=$(awk 'toupper($1) == "FROM" { last = $2 } END { print last }' "$DOCKERFILE")
[ "$RUNTIME" = "debian:bookworm-slim" ] || fail "the Dockerfile's runtime base is $RUNTIME; this script can stand in for debian:bookworm-slim only"
ensure_image debian:bookworm-slim make_debian
case "$BUILDER" in
  rust:*) ensure_image "$BUILDER" make_rust_builder ;;
  *) fail "the Dockerfile's builder is $BUILDER; this script can stand in for rust:* images only" ;;
esac
while read -r img; do
  case "$img" in
    *prometheus*) ensure_image "$img" make_prometheus ;;
    *tensorflow* | *tensorboard*) ensure_image "$img" make_tensorboard ;;
    *) fail "$COMPOSE_FILE uses $img, which this script cannot stand in for" ;;
  esac
done < <(sed -n 's/^ *image: *\([^$ ][^ ]*\) *$/\1/p' "$COMPOSE_FILE" | sort -u)
fig pulled_images "$(printf '%s\n' "${PULLED[@]}" | jq -R . | jq -sc 'map(select(. != ""))')"
fig stand_in_images "$(printf '%s\n' "${STOOD_IN[@]}" | jq -R . | jq -sc 'map(select(. != ""))')"
fig images_s "$(secs_since "$STANDIN_T0")"

# ---------------------------------------------------------------------------------------
STAGE="build"
log "docker build -f $DOCKERFILE (the builder stage compiles the project; several minutes)"
BUILD_T0=$(ms)
timeout 1500 docker build --network host -f "$DOCKERFILE" -t "$IMAGE" . >"$WORK/build.log" 2>&1 \
  || { tail -n 40 "$WORK/build.log" >&2; fail "docker build failed"; }
fig build_s "$(secs_since "$BUILD_T0")"
fig image_mb "$(docker image inspect -f '{{.Size}}' "$IMAGE" | awk '{ printf "%.1f", $1 / 1048576 }')"
log "built $IMAGE in $(secs_since "$BUILD_T0") s"

# ---------------------------------------------------------------------------------------
STAGE="up"
free_port() { python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'; }
export BUOY_IMAGE="$IMAGE" BUOY_TENSORBOARD_PORT BUOY_PROMETHEUS_PORT
BUOY_TENSORBOARD_PORT=$(free_port)
BUOY_PROMETHEUS_PORT=$(free_port)
# A budget the whole test cannot spend (the default, 400k steps, ends a run in about 2 min).
export BUOY_MAX_ENV_STEPS=100000000
SERVICES=$(compose 60 config --services)
UP_T0=$(ms)
PROJECT_UP=1
compose 300 up -d --no-build >"$WORK/up.log" 2>&1 \
  || { cat "$WORK/up.log" >&2; fail "compose up failed"; }

# service_ok NAME: running, and healthy where it has a health check.
service_ok() {
  local c s
  c=$(cid "$1")
  [ -n "$c" ] || return 1
  s=$(docker inspect -f '{{.State.Status}} {{if .State.Health}}{{.State.Health.Status}}{{else}}none{{end}}' "$c") || return 1
  [ "$s" = "running healthy" ] || [ "$s" = "running none" ]
}
all_ok() {
  local s
  for s in $SERVICES; do service_ok "$s" || return 1; done
}
wait_for 180 "every service up and healthy ($(echo $SERVICES))" all_ok
fig healthy_s "$(secs_since "$UP_T0")"
fig services "$(echo "$SERVICES" | jq -R . | jq -sc .)"

learner_json() { timeout 20 docker exec "$(cid learner)" buoy status --learner http://127.0.0.1:50061 2>/dev/null; }
replay_json() { timeout 20 docker exec "$(cid replay)" buoy status --replay http://127.0.0.1:50051 2>/dev/null; }
lget() { learner_json | jq -r "$1"; }

# ---------------------------------------------------------------------------------------
STAGE="training"
actors_on_new_policies() {
  learner_json | jq -e '.updates > 0 and (.actors | length) >= 2 and all(.actors[]; .policy_version > 1)' >/dev/null
}
wait_for 180 "the learner updates and both actors act on a policy version > 1" actors_on_new_policies
fig first_policy_s "$(secs_since "$UP_T0")"
u1=$(lget .updates)
t1=$(ms)
sleep 10
u2=$(lget .updates)
[ "$u2" -gt "$u1" ] || fail "the learner's updates did not rise ($u1 -> $u2 in 10 s)"
fig updates_per_s "$(awk -v a="$u1" -v b="$u2" -v t="$(secs_since "$t1")" 'BEGIN { printf "%.1f", (b - a) / t }')"
fig actor_policy_versions "$(learner_json | jq -c '[.actors[] | .policy_version]')"
log "learner at $u2 updates; actors on versions $(learner_json | jq -c '[.actors[] | .policy_version]')"

# ---------------------------------------------------------------------------------------
STAGE="prometheus"
PROM="http://127.0.0.1:$BUOY_PROMETHEUS_PORT"
targets_up() {
  curl -fsS -m 10 "$PROM/api/v1/targets" | jq -e '
    [.data.activeTargets[] | select(.labels.job | startswith("buoy"))] as $t
    | ($t | length) >= 2 and all($t[]; .health == "up")' >/dev/null
}
wait_for 90 "Prometheus reports every buoy target up" targets_up
fig prometheus_targets_up "$(curl -fsS "$PROM/api/v1/targets" | jq -c '[.data.activeTargets[] | select(.health == "up") | .labels.job]')"
learner_rate_scraped() {
  curl -fsS -m 10 "$PROM/api/v1/query?query=buoy_learner_perf_updates_per_s" | jq -e '.data.result | length > 0' >/dev/null
}
wait_for 60 "Prometheus has buoy_learner_perf_updates_per_s" learner_rate_scraped
fig prometheus_updates_per_s "$(curl -fsS "$PROM/api/v1/query?query=buoy_learner_perf_updates_per_s" | jq '.data.result[0].value[1] | tonumber')"

# ---------------------------------------------------------------------------------------
STAGE="tensorboard"
TB="http://127.0.0.1:$BUOY_TENSORBOARD_PORT"
tb_has_q1() { curl -fsS -m 10 "$TB/data/plugin/scalars/tags" | jq -e '[.[] | keys[]] | any(. == "loss/q1")' >/dev/null; }
wait_for 120 "TensorBoard serves the learner's scalars (loss/q1)" tb_has_q1
fig tensorboard_tags "$(curl -fsS "$TB/data/plugin/scalars/tags" | jq '[.[] | keys[]] | length')"

# ---------------------------------------------------------------------------------------
STAGE="actor crash"
actor=$(cid actor-0)
pid=$(docker inspect -f '{{.State.Pid}}' "$actor")
restarts0=$(docker inspect -f '{{.RestartCount}}' "$actor")
log "killing actor-0's process (host pid $pid) with SIGKILL"
KILL_T0=$(ms)
kill -KILL "$pid"
actor_restarted() {
  [ "$(docker inspect -f '{{.RestartCount}} {{.State.Running}}' "$actor")" = "$((restarts0 + 1)) true" ]
}
wait_for 60 "Docker restarted actor-0" actor_restarted
fig actor_restart_s "$WAITED_S"
reported_since_kill() {
  local ago
  ago=$(learner_json | jq -e '.actors[] | select(.actor_id == 0) | .last_report_ms_ago') || return 1
  [ "$ago" -lt "$(($(ms) - KILL_T0))" ]
}
wait_for 60 "the restarted actor-0 reports to the learner again" reported_since_kill
fig actor_reports_again_s "$(secs_since "$KILL_T0")"

# ---------------------------------------------------------------------------------------
STAGE="replay restart"
replay=$(cid replay)
size_before=$(replay_json | jq .size)
updates_before=$(lget .updates)
since=$(date +%s)
log "restarting the replay container (it holds $size_before transitions)"
RR_T0=$(ms)
timeout 120 docker restart -t 30 "$replay" >/dev/null
wait_for 90 "replay healthy again" service_ok replay
logs=$(timeout 60 docker logs --since "$since" "$replay" 2>&1)
ck_items=$(grep 'why="shutdown"' <<<"$logs" | grep -o 'items=[0-9]*' | tail -n1 | cut -d= -f2)
restored=$(grep ' restored ' <<<"$logs" | grep -o 'items=[0-9]*' | tail -n1 | cut -d= -f2)
[ -n "$ck_items" ] || fail "no shutdown checkpoint in the replay's log"
[ -n "$restored" ] || fail "the restarted replay did not restore a checkpoint"
[ "$restored" -eq "$ck_items" ] || fail "restored $restored items, checkpointed $ck_items"
[ "$restored" -ge "$size_before" ] || fail "restored $restored items, held $size_before before"
fig replay_size_before "$size_before"
fig replay_checkpoint_items "$ck_items"
fig replay_restored_items "$restored"
everyone_reconnected() {
  local r
  r=$(replay_json) || return 1
  jq -e --argjson n "$restored" '.size > $n and .sampled_total > 0' <<<"$r" >/dev/null || return 1
  [ "$(lget .updates)" -gt "$updates_before" ]
}
wait_for 120 "actors insert into the restored replay and the learner samples from it" everyone_reconnected
fig replay_reconnect_s "$(secs_since "$RR_T0")"

# ---------------------------------------------------------------------------------------
STAGE="down and up"
version_before=$(lget .policy_version)
updates_before=$(lget .updates)
log "compose down (volumes kept) at update $updates_before, version $version_before; then up"
DU_T0=$(ms)
compose 180 down -t 60 >"$WORK/down.log" 2>&1 \
  || { cat "$WORK/down.log" >&2; fail "compose down failed"; }
[ -z "$(compose 60 ps -q)" ] || fail "containers left after down"
compose 300 up -d --no-build >"$WORK/up2.log" 2>&1 \
  || { cat "$WORK/up2.log" >&2; fail "the second compose up failed"; }
wait_for 180 "every service up and healthy again" all_ok
resumed=$(timeout 60 docker logs "$(cid learner)" 2>&1 | grep ' resuming ' | tail -n1)
[ -n "$resumed" ] || fail "the learner did not resume from its checkpoint"
resumed_updates=$(grep -o ' updates=[0-9]*' <<<"$resumed" | cut -d= -f2)
[ "$resumed_updates" -ge "$updates_before" ] || fail "resumed at update $resumed_updates, was at $updates_before before down"
versions_rise() {
  local j
  j=$(learner_json) || return 1
  jq -e --argjson v "$version_before" --argjson u "$resumed_updates" \
    '.policy_version > $v and .updates > $u and (.actors | length) >= 2 and all(.actors[]; .policy_version > $v)' <<<"$j" >/dev/null
}
wait_for 180 "the resumed learner publishes versions above $version_before and both actors adopt them" versions_rise
v1=$(lget .policy_version)
sleep 5
v2=$(lget .policy_version)
[ "$v2" -gt "$v1" ] || fail "versions stopped rising after the resume ($v1 -> $v2)"
fig resume_updates "$resumed_updates"
fig resume_version_before "$version_before"
fig resume_version_after "$v2"
fig down_up_s "$(secs_since "$DU_T0")"
restored_up=$(timeout 60 docker logs "$(cid replay)" 2>&1 | grep -c ' restored ' || true)
[ "$restored_up" -ge 1 ] || fail "the replay did not restore its checkpoint after up"

STAGE="done"
log "every check held"
