#!/bin/bash
# alternate old / new code on the same 18 normal scenes, 3 rounds
for r in 1 2 3; do
  for v in old new; do
    d=/tmp/wold; [ $v = new ] && d=/tmp/wt
    (cd $d && /work/main/.venv/bin/python /tmp/p10/prof_cwd.py apple,bottle,bowl,box,can,hammer 2>&1 | grep -v INFO | awk -v v=$v -v r=$r '{print v, r, $1, $2, $3}')
  done
done
