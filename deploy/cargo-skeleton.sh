#!/bin/sh
# Copies a cargo workspace's manifests and lock file from SRC to DEST with empty targets in
# place of the sources, so that an image layer which builds DEST compiles every dependency
# and changes only when a Cargo.toml or Cargo.lock does (the Dockerfile's dependency layer).
set -eu
src=$1 dest=$2
cd "$src"
find . -path ./target -prune -o \( -name Cargo.toml -o -name Cargo.lock \) -print | while read -r f; do
  d=$(dirname "$f")
  mkdir -p "$dest/$d"
  cp "$f" "$dest/$f"
  [ "${f##*/}" = Cargo.toml ] || continue
  # The crate's usual targets, where it has them.
  [ -f "$d/src/lib.rs" ] && mkdir -p "$dest/$d/src" && : > "$dest/$d/src/lib.rs"
  [ -f "$d/src/main.rs" ] && mkdir -p "$dest/$d/src" && echo 'fn main() {}' > "$dest/$d/src/main.rs"
  [ -f "$d/build.rs" ] && echo 'fn main() {}' > "$dest/$d/build.rs"
  # Declared targets (`[[bench]]`, `[[bin]]`, by name or by path): cargo refuses a manifest
  # whose targets are missing.
  for p in "$d"/benches/*.rs; do
    [ -f "$p" ] && mkdir -p "$dest/$d/benches" && echo 'fn main() {}' > "$dest/$p"
  done
  sed -n 's/^path *= *"\(.*\.rs\)".*/\1/p' "$f" | while read -r p; do
    mkdir -p "$dest/$d/$(dirname "$p")"
    [ -f "$dest/$d/$p" ] || echo 'fn main() {}' > "$dest/$d/$p"
  done
done
