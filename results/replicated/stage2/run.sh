#!/bin/bash
# Stage 2 of results/replicated/PLAN.md, from the frozen worktree (/work/frozen at 5361076), resumable: rerun as is.
cd /work/main && . .venv/bin/activate
[ -d /work/frozen ] || git worktree add --detach /work/frozen 5361076   # the code stage 2 runs, fixed
export PYTHONPATH=/work/frozen/src
S=runs/replicated/stage2
mkdir -p $S
common="--preset cpu --base-seeds 0-5 --cooperator-steps 2000000 --resume"
/usr/bin/time -v gamma replicate --layout cramped_room --methods FCP,FCP+GAMMA,GAMMA-HA-DFT \
    --hypotheses 'FCP+GAMMA>FCP,GAMMA-HA-DFT>FCP' $common --out $S/cramped_room >> $S/cramped_room.log 2>&1
echo "cramped_room rc=$?" >> $S/done.txt
/usr/bin/time -v gamma replicate --layout coordination_ring --methods FCP,FCP+GAMMA,GAMMA-HA-DFT \
    --hypotheses 'FCP+GAMMA>FCP,GAMMA-HA-DFT>FCP' $common --out $S/coordination_ring >> $S/coordination_ring.log 2>&1
echo "coordination_ring rc=$?" >> $S/done.txt
/usr/bin/time -v gamma replicate --layout cramped_room --vae-schedule official --methods FCP,FCP+GAMMA \
    --hypotheses 'FCP+GAMMA>FCP' $common --out $S/cramped_room-official >> $S/cramped_room-official.log 2>&1
echo "cramped_room-official rc=$?" >> $S/done.txt
