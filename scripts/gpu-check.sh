#!/usr/bin/env bash
# A short check of the GPU backend on a machine with a real GPU but no Rust toolchain and no
# network, in two phases:
#
#   scripts/gpu-check.sh prepare   # here: build, strip and pack the binaries into
#                                  # target/gpu-check/ (git-ignored; carry that folder over)
#   scripts/gpu-check.sh run       # there: device and limits, the GPU test binaries, the
#                                  # throughput grid and one end-to-end run, as files in $OUT
#
# `run` fits in 10 minutes: every step has its own timeout, and a step that fails or times out
# is recorded (rc 124 for a timeout) and the next one runs. GPU_CHECK_QUICK=1 shrinks every
# size (a few learners, short measurements) to try the phase on a software adapter.
# docs/performance.md says what the results are for.
set -uo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
pack="${GPU_CHECK_DIR:-$root/target/gpu-check}"
# The integration tests are one binary (`it`); these of its modules drive the GPU backend
# through the library (no `standup` binary or source tree needed at run time).
tests=(gpu_physics gpu_rng gpu_learner gpu_grid hierarchical)
limit_mib=60

prepare() {
    set -e
    cd "$root"
    rm -rf "$pack"
    mkdir -p "$pack/bin"
    # `cargo test` builds the `standup` binary too, with the same features as the tests.
    cargo test --release --no-run --message-format=json --test it >"$pack/cargo.json"
    exe=$(grep -o '"executable":"[^"]*/deps/it-[0-9a-f]*"' "$pack/cargo.json" |
        tail -1 | cut -d'"' -f4)
    [ -n "$exe" ] || { echo "gpu-check: no test binary for tests/it" >&2; exit 1; }
    cp "$exe" "$pack/bin/it"
    cp "${CARGO_TARGET_DIR:-target}/release/standup" "$pack/bin/standup"
    rm "$pack/cargo.json"
    strip "$pack/bin/"*
    cp "$0" "$pack/gpu-check.sh"
    {
        echo "{"
        echo "  \"commit\": \"$(git rev-parse HEAD)\","
        local dirty=true
        [ -n "$(git status --porcelain --untracked-files=no)" ] || dirty=false
        echo "  \"dirty\": $dirty,"
        echo "  \"built\": \"$(date -u +%Y-%m-%dT%H:%M:%SZ)\","
        echo "  \"rustc\": \"$(rustc --version)\","
        echo "  \"files\": {"
        local first=1
        for f in "$pack"/bin/*; do
            [ $first = 1 ] || echo ","
            first=0
            printf '    "bin/%s": {"bytes": %s, "sha256": "%s"}' "$(basename "$f")" \
                "$(stat -c %s "$f")" "$(sha256sum "$f" | cut -d' ' -f1)"
        done
        echo ""
        echo "  }"
        echo "}"
    } >"$pack/manifest.json"
    local bytes
    bytes=$(du -sb "$pack" | cut -f1)
    echo "gpu-check: packed $(ls "$pack/bin" | wc -l) binaries into $pack: $((bytes >> 20)) MiB"
    if [ "$bytes" -gt $((limit_mib << 20)) ]; then
        echo "gpu-check: $pack is over $limit_mib MiB" >&2
        exit 1
    fi
}

# step NAME SECONDS FILE COMMAND...: run COMMAND with a timeout, its stdout into $OUT/FILE and
# its stderr into $OUT/NAME.err; append {name, rc, seconds, file} to the step list.
step() {
    local name=$1 secs=$2 file=$3
    shift 3
    local t0 t1 rc ms
    t0=$(date +%s%N)
    timeout --kill-after=5 "$secs" "$@" >"$OUT/$file" 2>"$OUT/$name.err"
    rc=$?
    t1=$(date +%s%N)
    ms=$(((t1 - t0) / 1000000))
    printf '%s{"name": "%s", "rc": %d, "timeout_s": %d, "seconds": %d.%03d, "file": "%s"}' \
        "$sep" "$name" "$rc" "$secs" $((ms / 1000)) $((ms % 1000)) "$file" >>"$OUT/steps.part"
    sep=$',\n    '
    echo "gpu-check: $name: rc $rc ($((ms / 1000)) s)" >&2
}

run() {
    OUT="${OUT:-$pack/out}"
    mkdir -p "$OUT"
    local bin="$pack/bin"
    [ -x "$bin/standup" ] || { echo "gpu-check: no $bin/standup; run prepare first" >&2; exit 1; }
    export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$(mktemp -d)}"
    local quick="${GPU_CHECK_QUICK:-0}"
    local learners units seconds spc train_n train_trials test_s gpu_s cpu_s train_s
    local grid_learners grid_s
    if [ "$quick" = 1 ]; then
        learners=64,256 units=0,50 seconds=0.2 spc=5 train_n=16 train_trials=1
        grid_learners=16,64 test_s=600 gpu_s=300 cpu_s=300 grid_s=200 train_s=120
    else
        # Sized for an H100/H200 with 16 cores, the timeouts adding up to 570 s, under 10
        # minutes (80 + 5 × 33 + 110 + 80 + 2 × 45 + 45 s): the tests take seconds there;
        # each adaptive bench runs 12 measurements (physics at 3 sizes, plain at 3 unit
        # counts × 3 sizes) of 2 s, plus the pre-growing of the networks on the CPU; each
        # grid bench 6 (grid and pendulum at 64, 1024 and 4096 learners).
        learners=1024,4096,16384 units=0,250,1000 seconds=2 spc=20
        train_n=4096 train_trials="${GPU_CHECK_TRIALS:-10}" grid_learners=64,1024,4096
        test_s=33 gpu_s=110 cpu_s=80 grid_s=45 train_s=45
    fi
    sep=""
    : >"$OUT/steps.part"
    cp "$pack/manifest.json" "$OUT/manifest.json" 2>/dev/null
    step host 10 host.txt bash -c 'uname -a; nproc; free -g; date -u'
    if command -v nvidia-smi >/dev/null; then
        step nvidia-smi 20 nvidia-smi.txt nvidia-smi -q
    fi
    if command -v vulkaninfo >/dev/null; then
        step vulkaninfo 20 vulkaninfo.txt vulkaninfo --summary
    fi
    step adapter 30 adapter.json "$bin/standup" bench --adapter-info
    for t in "${tests[@]}"; do
        step "test-$t" "$test_s" "test-$t.txt" "$bin/it" "$t::" --test-threads 1 --nocapture
    done
    local threads
    threads=$(nproc)
    # Both backends over the grid. Only quick mode takes a software adapter: on the GPU machine
    # one would mean that its driver is missing, and the GPU steps fail saying so.
    local allow=()
    [ "$quick" = 1 ] && allow=(--allow-software-adapter)
    step bench-gpu "$gpu_s" bench-gpu.jsonl "$bin/standup" bench --json --backend gpu \
        "${allow[@]}" --mode physics,plain --units "$units" --learners "$learners" \
        --steps-per-call "$spc" --seconds "$seconds"
    step bench-cpu "$cpu_s" bench-cpu.jsonl "$bin/standup" bench --json --backend cpu \
        --threads "$threads" --mode physics,plain --units "$units" --learners "$learners" \
        --steps-per-call "$spc" --seconds "$seconds"
    # The fixed grids: the paper's 13,230-unit grid and the pendulum's 15 × 15.
    step bench-grid-gpu "$grid_s" bench-grid-gpu.jsonl "$bin/standup" bench --json \
        --backend gpu "${allow[@]}" --mode grid,pendulum --learners "$grid_learners" \
        --steps-per-call "$spc" --seconds "$seconds"
    step bench-grid-cpu "$grid_s" bench-grid-cpu.jsonl "$bin/standup" bench --json \
        --backend cpu --threads "$threads" --mode grid,pendulum --learners "$grid_learners" \
        --steps-per-call "$spc" --seconds "$seconds"
    rm -rf "$OUT/train"
    step train "$train_s" train.txt "$bin/standup" train --backend gpu "${allow[@]}" \
        --task plain --learners "$train_n" --trials "$train_trials" --quiet --out "$OUT/train"
    {
        echo "{"
        echo "  \"quick\": $([ "$quick" = 1 ] && echo true || echo false),"
        local adapter
        adapter=$(tr -d '\n' <"$OUT/adapter.json" 2>/dev/null)
        echo "  \"adapter\": ${adapter:-null},"
        echo "  \"steps\": ["
        echo "    $(cat "$OUT/steps.part")"
        echo "  ]"
        echo "}"
    } >"$OUT/summary.json"
    rm -f "$OUT/steps.part"
    echo "gpu-check: results in $OUT (summary.json)" >&2
}

case "${1:-}" in
prepare) prepare ;;
run) run ;;
*)
    echo "usage: scripts/gpu-check.sh prepare|run" >&2
    exit 2
    ;;
esac
