#!/usr/bin/env bash
# Regenerates the Python stubs of proto/ (buoy.v1) into python/buoy/v1/ with grpcio-tools:
#   pip install grpcio-tools && python/gen_proto.sh
# The stubs are committed, so neither building nor installing the wheel needs grpcio-tools.
set -euo pipefail
cd "$(dirname "$0")/.."
python="${PYTHON:-python3}"
"$python" -m grpc_tools.protoc -I proto/proto --python_out=python --pyi_out=python \
  --grpc_python_out=python proto/proto/buoy/v1/replay.proto proto/proto/buoy/v1/policy.proto
touch python/buoy/v1/__init__.py
