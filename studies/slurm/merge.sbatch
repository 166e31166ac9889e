#!/bin/bash
# Merges the shards of a study (after the array job succeeded) into
# OUT_DIR/runs.parquet and summary.parquet, then draws the report.
#
#   sbatch --dependency=afterok:ARRAY_JOB_ID studies/slurm/merge.sbatch OUT_DIR
#SBATCH --job-name=forcesweep-merge
#SBATCH --cpus-per-task=1
#SBATCH --output=forcesweep-merge-%j.out
set -euo pipefail
out=${1:?usage: merge.sbatch OUT_DIR [REPORT_DIR]}
if [ -n "${2:-}" ]; then
    exec "${FORCESWEEP:-forcesweep}" merge "$out" --report-dir "$2"
fi
exec "${FORCESWEEP:-forcesweep}" merge "$out"
