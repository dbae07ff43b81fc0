#!/usr/bin/env bash
# Banks a study served by a running coordinator: bank.sh RUN_DIR STUDY_ID OUT_DIR [URL]
# (RUN_DIR holds coordinator.db and coordinator.db.artifacts/). See studies/README.md.
#
# The artifact store is copied as loose content-addressed files (OUT_DIR/artifacts/), so git
# stores each file once however often the study is banked. A running trial's resume point
# (its newest uploaded checkpoint, ~18 MB for a full Base Frame training) is replaced at every
# bank: bank once per working session, at its end, not after every checkpoint.
set -euo pipefail
run=$1; id=$2; out=$3; url=${4:-http://127.0.0.1:8090}
mkdir -p "$out"
rm -f "$out/coordinator.db"
python3 - "$run/coordinator.db" "$out/coordinator.db" <<'PY'
import sqlite3, sys
src = sqlite3.connect(sys.argv[1])
src.execute("VACUUM INTO ?", (sys.argv[2],))
PY
rm -rf "$out/artifacts" "$out/artifacts.tar.gz"
# Only the files something refers to: trials' checkpoints, metrics and extra artifacts, resume
# points, warm starts. A file the store kept without a reference is left behind (and named).
python3 - "$out/coordinator.db" "$run/coordinator.db.artifacts" "$out/artifacts" <<'PY'
import json, os, re, shutil, sqlite3, sys
db, src, dst = sys.argv[1:]
c = sqlite3.connect(db)
refs = set()
for ck, mt, resume in c.execute("SELECT checkpoint_sha, metrics_sha, resume_json FROM trials"):
    refs.update(x for x in (ck, mt) if x)
    if resume:
        refs.update(re.findall(r"[0-9a-f]{64}", resume))
refs.update(r[0] for r in c.execute("SELECT sha256 FROM trial_artifacts"))
for (cfg,) in c.execute("SELECT config_json FROM studies"):
    refs.update(re.findall(r"[0-9a-f]{64}", cfg))
stored = {f for d in os.listdir(src) if len(d) == 2 for f in os.listdir(os.path.join(src, d))}
for sha in sorted(refs & stored):
    os.makedirs(os.path.join(dst, sha[:2]), exist_ok=True)
    shutil.copy2(os.path.join(src, sha[:2], sha), os.path.join(dst, sha[:2], sha))
for sha in sorted(stored - refs):
    print(f"not banked (no reference): {sha} ({os.path.getsize(os.path.join(src, sha[:2], sha))} bytes)")
missing = refs - stored
if missing:
    sys.exit(f"referenced but not in the store: {sorted(missing)}")
PY
rm -rf "$out/export"
target/release/coordinator export "$id" --out "$out/export" --url "$url"
# The report: leaderboard, convergence and GP posterior figures (report.md, *.svg).
rm -rf "$out/report"
target/release/skate-local --report-from "$url" --study "$id" --dir "$out/report"
du -sh "$out"/*
