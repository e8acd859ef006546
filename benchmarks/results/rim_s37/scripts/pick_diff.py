"""Trials whose outcome differs between two pick runs of the same seeds, for one category.

python benchmarks/results/rim_s37/scripts/pick_diff.py A.json B.json hammer
"""

import json
import sys


def trials(path: str, category: str) -> dict[int, dict]:
    with open(path) as f:
        return {t["seed"]: t for t in json.load(f)["trials"] if t["category"] == category}


def main() -> None:
    a, b = trials(sys.argv[1], sys.argv[3]), trials(sys.argv[2], sys.argv[3])
    for s in sorted(a.keys() & b.keys()):
        if a[s]["success"] != b[s]["success"]:
            t = a[s]
            print(s, t["layout"], t["clutter"], t["outcome"], "->", b[s]["outcome"], b[s]["detail"])
    print(
        "held:", sum(t["success"] for t in a.values()), "->", sum(t["success"] for t in b.values())
    )


if __name__ == "__main__":
    main()
