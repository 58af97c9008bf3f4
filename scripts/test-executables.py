"""Lists the test executables of a `cargo test --no-run --message-format=json`
build (read from stdin), one `manifest-dir<TAB>executable<TAB>target` line
each, in build order. `--in DIR` keeps the crate whose manifest is in DIR,
`--not-in DIR` every other one. scripts/test.sh runs them itself, so that
one cargo call (one feature resolution) builds everything it runs."""

import json
import os
import sys


def main() -> int:
    if len(sys.argv) != 3 or sys.argv[1] not in ("--in", "--not-in"):
        print("usage: test-executables.py --in|--not-in DIR < cargo-json", file=sys.stderr)
        return 2
    keep_in = sys.argv[1] == "--in"
    where = os.path.realpath(sys.argv[2])
    seen = set()
    for line in sys.stdin:
        try:
            m = json.loads(line)
        except ValueError:
            continue
        if m.get("reason") != "compiler-artifact" or not m.get("executable"):
            continue
        if not m.get("profile", {}).get("test"):
            continue
        crate_dir = os.path.dirname(os.path.realpath(m["manifest_path"]))
        if (crate_dir == where) != keep_in or m["executable"] in seen:
            continue
        seen.add(m["executable"])
        print(f"{crate_dir}\t{m['executable']}\t{m['target']['name']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
