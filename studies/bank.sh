#!/usr/bin/env bash
# Banks a study served by a running coordinator: bank.sh RUN_DIR STUDY_ID OUT_DIR [URL]
# (RUN_DIR holds coordinator.db and coordinator.db.artifacts/). See studies/README.md.
set -euo pipefail
run=$1; id=$2; out=$3; url=${4:-http://127.0.0.1:8090}
mkdir -p "$out"
rm -f "$out/coordinator.db"
python3 - "$run/coordinator.db" "$out/coordinator.db" <<'PY'
import sqlite3, sys
src = sqlite3.connect(sys.argv[1])
src.execute("VACUUM INTO ?", (sys.argv[2],))
PY
tar -czf "$out/artifacts.tar.gz" -C "$run" coordinator.db.artifacts
rm -rf "$out/export"
target/release/coordinator export "$id" --out "$out/export" --url "$url"
du -sh "$out"/*
