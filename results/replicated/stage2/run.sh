#!/bin/bash
# Stage 2 of results/replicated/PLAN.md, from the frozen worktree (/work/frozen at 5361076), resumable: rerun as is.
# drive.py runs what `gamma replicate --resume` runs, base seed by base seed, and commits each base seed's
# results.json under results/replicated/stage2/RUN/ as it lands (runs/ does not outlive a session on these machines).
cd /work/main && . .venv/bin/activate
[ -d /work/frozen ] || git worktree add --detach /work/frozen 5361076   # the code stage 2 runs, fixed
export PYTHONPATH=/work/frozen/src
mkdir -p runs/replicated/stage2
/usr/bin/time -v python results/replicated/stage2/drive.py >> runs/replicated/stage2/drive.log 2>&1
echo "drive rc=$? $(date -Is)" >> runs/replicated/stage2/done.txt
