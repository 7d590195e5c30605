"""Print the packages whose installed version differs from the lock (used by `make test-latest`).

    pip freeze --exclude-editable | python tools/lock_diff.py requirements.lock
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

PIN = re.compile(r"^([A-Za-z0-9_.\-]+)==([^\s;\\]+)")


def pins(lines) -> dict[str, str]:
    """{normalised name: version} of the `name==version` lines."""
    out = {}
    for line in lines:
        if m := PIN.match(line.strip()):
            out[re.sub(r"[-_.]+", "-", m.group(1)).lower()] = m.group(2)
    return out


def main() -> None:
    locked = pins(Path(sys.argv[1]).read_text().splitlines())
    installed = pins(sys.stdin)
    moved = [(name, locked.get(name), installed.get(name)) for name in sorted(set(locked) | set(installed))
             if locked.get(name) != installed.get(name)]
    if not moved:
        print("test-latest: the newest allowed versions are the locked ones")
        return
    print(f"test-latest: {len(moved)} packages differ from {sys.argv[1]} (locked -> newest):")
    for name, old, new in moved:
        print(f"  {name:<28} {old or '-':>14} -> {new or '-'}")


if __name__ == "__main__":
    main()
