"""``python -m dsmc_ros.runkey PATH``: write a new run key file (mode 0600, never over one)."""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
import sys

from .keys import KeyFileError, write_key_file


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m dsmc_ros.runkey PATH``: write a new key file (mode 0600, never over one)."""
    arguments = list(sys.argv[1:] if argv is None else argv)
    if len(arguments) != 1 or arguments[0].startswith('-'):
        print('usage: python -m dsmc_ros.runkey PATH   (writes a new run key, mode 0600)',
              file=sys.stderr)
        return 2
    try:
        write_key_file(Path(arguments[0]))
    except KeyFileError as error:
        print(f'dsmc_ros.runkey: error: {error}', file=sys.stderr)
        return 1
    print(f'wrote a new run key to {arguments[0]}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
