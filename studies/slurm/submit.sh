#!/bin/bash
# Submits a study as an N-task Slurm job array plus a merge job that runs
# only if every task succeeded.
#
#   studies/slurm/submit.sh STUDY.toml OUT_DIR N [extra sbatch options...]
#
# Set FORCESWEEP to the binary's path if it is not on the compute nodes' PATH
# (e.g. FORCESWEEP=$PWD/target/release/forcesweep). Extra options (such as
# --wait or --partition=...) go to both sbatch calls.
set -euo pipefail
study=${1:?usage: submit.sh STUDY.toml OUT_DIR N [sbatch options]}
out=${2:?usage: submit.sh STUDY.toml OUT_DIR N [sbatch options]}
n=${3:?usage: submit.sh STUDY.toml OUT_DIR N [sbatch options]}
shift 3
here=$(cd "$(dirname "$0")" && pwd)
mkdir -p "$out"
array=$(sbatch --parsable --export=ALL --array="0-$((n - 1))" "$@" "$here/array.sbatch" "$study" "$out" "$n")
array=${array%%;*}
merge=$(sbatch --parsable --export=ALL --dependency="afterok:$array" "$@" "$here/merge.sbatch" "$out")
echo "array job $array ($n tasks), merge job $merge → $out/runs.parquet"
