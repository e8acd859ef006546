#!/bin/bash
# Session 10's in-process latency A/B: the session's first commit (29856aa, in /tmp/wold) and
# its new code (in /tmp/wt) alternately on the same 18 normal-clutter scenes (mkobs.py 3), three
# rounds; each line: version round category seed ms.  git worktree add /tmp/wold 29856aa; ...
S=$(cd "$(dirname "$0")" && pwd)
for r in 1 2 3; do
  for v in old new; do
    d=/tmp/wold; [ $v = new ] && d=/tmp/wt
    (cd $d && /work/main/.venv/bin/python "$S/prof_cwd.py" apple,bottle,bowl,box,can,hammer 2>&1 \
      | grep -v INFO | awk -v v=$v -v r=$r '{print v, r, $1, $2, $3}')
  done
done
