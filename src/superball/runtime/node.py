"""``python -m superball.runtime.node ROLE NAME RUNTIME_JSON [INCARNATION]``: one node of a runtime, started by the
supervisor (or by hand on a second machine, with a ``runtime.json`` whose ``connect`` names the first's router)."""

from __future__ import annotations

import sys

from superball.errors import UserError
from superball.runtime.nodes import run_node


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) not in (3, 4):
        print(__doc__, file=sys.stderr)
        return 2
    try:
        return run_node(args[0], args[1], args[2], int(args[3]) if len(args) == 4 else 0)
    except UserError as e:
        print(f"superball runtime node {args[1]}: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
