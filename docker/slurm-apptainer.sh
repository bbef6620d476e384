#!/bin/bash
# Example: cohort's job array on a Slurm cluster through Apptainer/Singularity, with the image
# built from docker/Dockerfile (docker build -f docker/Dockerfile -t cohort . ; then
# apptainer build cohort.sif docker-daemon://cohort:latest). `cohort slurm` writes the array and
# merge scripts; --cohort makes every task call cohort inside the image:
#
#   cohort slurm manifest.toml --array 16 --cpus 4 --cohort "apptainer exec --bind $PWD cohort.sif cohort" --submit
#
# The same, written out for one array task:
#SBATCH --array=0-15
#SBATCH --cpus-per-task=4
set -euo pipefail
apptainer exec --bind "$PWD" cohort.sif cohort run manifest.toml --shard auto --workers "${SLURM_CPUS_PER_TASK:-4}"
