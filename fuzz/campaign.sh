#!/usr/bin/env bash
# The fuzz campaign: each target in turn for SECONDS (default 900) on one job, in fork mode so
# that a crash, timeout or OOM is recorded in artifacts/<target>/ and the run goes on. Runs the
# binaries `cargo +nightly fuzz build -s none` built (so editing the library meanwhile does not
# rebuild them). Logs: logs/<target>.log, logs/summary.txt. Usage: ./campaign.sh [SECONDS] [TARGET...]
set -u
cd "$(dirname "$0")"
secs=${1:-900}
shift || true
if [ $# -gt 0 ]; then targets=("$@"); else targets=(parse config replay study matrix); fi
bin=target/x86_64-unknown-linux-gnu/release
mkdir -p logs
for t in "${targets[@]}"; do
    case $t in
        parse) len=4096; seeds=(seeds/parse ../specs ../tests/fixtures/spec/ok ../tests/fixtures/spec/err) ;;
        config) len=4096; seeds=(seeds/config) ;;
        replay) len=16384; seeds=(seeds/replay) ;;
        study) len=8192; seeds=(seeds/study ../studies) ;;
        matrix) len=4096; seeds=(seeds/matrix) ;;
        *) echo "unknown target $t"; exit 2 ;;
    esac
    mkdir -p "corpus/$t" "artifacts/$t"
    start=$(date +%s)
    nice -n 5 "$bin/$t" "corpus/$t" "${seeds[@]}" \
        -max_total_time="$secs" -rss_limit_mb=2048 -max_len="$len" -timeout=10 \
        -fork=1 -ignore_crashes=1 -ignore_timeouts=1 -ignore_ooms=1 \
        -artifact_prefix="artifacts/$t/" > "logs/$t.log" 2>&1
    echo "$t: exit $? after $(( $(date +%s) - start )) s, corpus $(ls "corpus/$t" | wc -l) files," \
        "artifacts $(ls "artifacts/$t" | wc -l)" | tee -a logs/summary.txt
done
