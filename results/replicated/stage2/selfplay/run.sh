#!/bin/bash
# The self-play search of results/replicated/PLAN.md, with the package of a frozen worktree
# (/work/frozen-selfplay at 94ebd5c); records land here and are committed; resumable: rerun as is.
# It waits for stage 2's drive.py to finish first, so the two do not share the CPU.
cd /work/main && . .venv/bin/activate
[ -d /work/frozen-selfplay ] || git worktree add --detach /work/frozen-selfplay 94ebd5c26dfa759de6493ee24d3c37d322f8cdfe
while pgrep -f "stage2/drive.py" > /dev/null; do sleep 60; done
export PYTHONPATH=/work/frozen-selfplay/src
mkdir -p runs/replicated/stage2/selfplay
/usr/bin/time -v python results/replicated/stage2/selfplay/search.py >> runs/replicated/stage2/selfplay/search.log 2>&1
echo "search rc=$? $(date -Is)" >> runs/replicated/stage2/selfplay/done.txt
