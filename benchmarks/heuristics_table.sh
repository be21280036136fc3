#!/bin/sh
# Issue 11, "Must show" 1: greedy and random, swept and point capture, on all 9 standard
# cells (grid3x3, grid4x5, city x P6-E3, P7-E4, P8-E5), 30 episodes each, default
# background. Prints one table; takes about 15 min on 2 cores.
set -e
exec "${PEPCRL_TOOLS:-.venv/bin/pepcrl-tools}" bench heuristics \
    --map grid3x3,grid4x5,city --scenario P6-E3,P7-E4,P8-E5 --episodes 30 --seed 0 --workers 2
