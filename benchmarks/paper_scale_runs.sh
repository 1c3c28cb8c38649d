#!/bin/sh
# Paper-scale comparison: I = 20, J = 100, uniform sensors, seed 0, 100 evaluation episodes (CRN).
# Run from the folder that should hold the results; train-rl must be on PATH.
T=train-rl
S="--set num_uavs=20 --set num_sensors=100 --set layout=uniform --seed 0 --no-progress"
for a in rstd namas circular greedy; do $T --algo $a $S --eval-episodes 100 --out i20_$a; done
$T --algo mfhppo $S --train-episodes 3000 --eval-episodes 100 --out i20_mfhppo
$T --algo madqn $S --train-episodes 3000 --eval-episodes 100 --out i20_madqn
$T --algo mfhppo-nolstm $S --train-episodes 3000 --eval-episodes 100 --out i20_mfhppo-nolstm
$T --algo ppo $S --train-episodes 3000 --eval-episodes 100 --out i20_ppo
