#!/usr/bin/env bash
# Called by .github/workflows/verify-pr.yml with the base and head commits of a pull request.
# Installs the base (the trusted code), runs `hgrail-bench verify-pr`, and writes the ledger
# lines it appended to ledger-lines.jsonl (the workflow's artifact; a maintainer appends them
# with `hgrail-bench verifier add` after merging). Exits non-zero when anything was refused
# or failed.
set -euo pipefail
base="$1"
head="$2"
cd "$(dirname "$0")/.."
if [ -z "${HGRAIL_BENCH_VERIFIER_KEY:-}" ]; then
  echo "no verifier key (the repository secret HGRAIL_BENCH_VERIFIER_KEY)" >&2
  exit 2
fi
python3 -m venv .venv
.venv/bin/pip install -q -c constraints.txt -e ".[torchrl]" --config-settings editable_mode=strict
ledger=leaderboard/submissions/ledger.jsonl
before=$(wc -l < "$ledger")
status=0
OMP_NUM_THREADS=1 .venv/bin/hgrail-bench verify-pr "$base" "$head" --repo . || status=$?
tail -n "+$((before + 1))" "$ledger" > ledger-lines.jsonl
echo "$(wc -l < ledger-lines.jsonl) signed ledger lines in ledger-lines.jsonl"
exit "$status"
