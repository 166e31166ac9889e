#!/usr/bin/env bash
# A real Slurm job array on a single-node cluster started here on localhost:
# studies/ci.toml (with more runs, so that its tasks take seconds) as a
# 4-task array (sbatch --wait) plus the dependent merge job, compared byte
# for byte with a single-process run. The node declares 8 CPUs, so all four
# 2-CPU tasks run at the same time into one folder, as on a real cluster;
# the test checks from their manifests that they truly overlapped.
#
#   .ci/slurm-test.sh PATH/TO/forcesweep
#
# Needs root (it installs Debian's slurm and munge packages when missing and
# runs the daemons as root). Skips, saying why, only when the packages cannot
# be installed.
set -euo pipefail
bin=$(realpath "${1:?usage: slurm-test.sh PATH/TO/forcesweep}")
repo=$(cd "$(dirname "$0")/.." && pwd)

if ! command -v slurmctld >/dev/null || ! command -v slurmd >/dev/null || ! command -v sbatch >/dev/null || ! command -v munged >/dev/null; then
    echo "slurm-test: installing slurmctld slurmd slurm-client munge"
    if ! { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
        slurmctld slurmd slurm-client munge >/dev/null; }; then
        echo "slurm-test: SKIPPED: the Slurm packages could not be installed on this machine"
        exit 0
    fi
fi

work=$(mktemp -d /tmp/forcesweep-slurm.XXXXXX)
cleanup() {
    for pid in "$work"/slurmd.pid "$work"/slurmctld.pid "$work"/munged.pid; do
        [ -f "$pid" ] && kill "$(cat "$pid")" 2>/dev/null || true
    done
    sleep 1
    rm -rf "$work"
}
trap cleanup EXIT

mkdir -p "$work/munge" "$work/state" "$work/spool" "$work/out"
chmod 0755 "$work" "$work/munge"
dd if=/dev/urandom of="$work/munge.key" bs=1024 count=1 status=none
chmod 0400 "$work/munge.key"
munged --force --socket="$work/munge/munge.socket" --key-file="$work/munge.key" \
    --pid-file="$work/munged.pid" --log-file="$work/munged.log" --seed-file="$work/munge.seed"

cat >"$work/slurm.conf" <<CONF
ClusterName=forcesweep-ci
SlurmctldHost=localhost
SlurmUser=root
SlurmdUser=root
SlurmctldPort=16817
SlurmdPort=16818
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$work/munge/munge.socket
StateSaveLocation=$work/state
SlurmdSpoolDir=$work/spool
SlurmctldPidFile=$work/slurmctld.pid
SlurmdPidFile=$work/slurmd.pid
SlurmctldLogFile=$work/slurmctld.log
SlurmdLogFile=$work/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
MpiDefault=none
SchedulerType=sched/backfill
SchedulerParameters=sched_interval=1,bf_interval=1
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=2
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SlurmdParameters=config_overrides
NodeName=localhost CPUs=8 State=UNKNOWN
PartitionName=ci Nodes=localhost Default=YES MaxTime=INFINITE State=UP
CONF
export SLURM_CONF="$work/slurm.conf"
slurmctld
slurmd -N localhost
for _ in $(seq 1 60); do
    state=$(sinfo -h -N -o %T 2>/dev/null | head -n1 || true)
    [ "$state" = idle ] && break
    sleep 0.5
done
if [ "$state" != idle ]; then
    echo "slurm-test: the node did not come up (state '$state')"
    tail -n 20 "$work"/slurmctld.log "$work"/slurmd.log || true
    exit 1
fi
echo "slurm-test: single-node cluster up"

cd "$work"
sed 's/^runs = .*/runs = 1500/' "$repo/studies/ci.toml" >"$work/overlap.toml"
start=$(date +%s)
FORCESWEEP="$bin" "$repo/studies/slurm/submit.sh" "$work/overlap.toml" "$work/out" 4 --wait --chdir="$work"
# `sbatch --wait` on the merge job returns once it has finished.
for _ in $(seq 1 120); do
    [ -f "$work/out/manifest.json" ] && break
    sleep 0.5
done
if [ ! -f "$work/out/manifest.json" ]; then
    echo "slurm-test: the merge job did not finish"
    cat "$work"/forcesweep-*.out 2>/dev/null || true
    exit 1
fi
# The four tasks must have run at the same time: every task started before
# any finished (manifest times have millisecond resolution).
python3 - "$work/out" <<'PY'
import json, sys, glob
ms = [json.load(open(p)) for p in sorted(glob.glob(sys.argv[1] + "/manifest-*-of-4.json"))]
assert len(ms) == 4, f"{len(ms)} shard manifests"
last_start = max(m["started"] for m in ms)
first_end = min(m["finished"] for m in ms)
print(f"slurm-test: last task started {last_start}, first finished {first_end}")
if not last_start < first_end:
    sys.exit("slurm-test: the array tasks did not overlap in time")
PY
"$bin" run "$work/overlap.toml" --out "$work/single" --no-report --quiet
for t in runs.parquet summary.parquet; do
    cmp "$work/out/$t" "$work/single/$t"
done
echo "slurm-test: 4 overlapping array tasks + merge equal the single-process run byte for byte ($(( $(date +%s) - start )) s)"
