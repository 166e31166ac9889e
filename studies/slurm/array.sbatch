#!/bin/bash
# One task of a forcesweep study split across a Slurm job array.
#
#   sbatch --array=0-$((N-1)) studies/slurm/array.sbatch STUDY.toml OUT_DIR N
#
# Task I runs the contiguous shard I of N (its index comes from
# SLURM_ARRAY_TASK_ID) and writes OUT_DIR/runs-I-of-N.parquet plus its
# manifest; all tasks share OUT_DIR. `studies/slurm/submit.sh` submits the
# array and the dependent merge job together.
#SBATCH --job-name=forcesweep
#SBATCH --cpus-per-task=2
#SBATCH --output=forcesweep-%A_%a.out
set -euo pipefail
study=${1:?usage: array.sbatch STUDY.toml OUT_DIR N}
out=${2:?usage: array.sbatch STUDY.toml OUT_DIR N}
shards=${3:-${SLURM_ARRAY_TASK_COUNT:?give N, the number of array tasks}}
exec "${FORCESWEEP:-forcesweep}" run "$study" --out "$out" --shard "auto/$shards" \
    --threads "${SLURM_CPUS_PER_TASK:-0}" --quiet
