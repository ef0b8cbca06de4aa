"""Service administration: `python -m app.cli migrate | downgrade REV | create-api-key NAME`."""

from __future__ import annotations

import argparse
import sys

from app.core import migrate
from app.core.config import get_settings
from app.core.db import session_scope
from app.core.security import add_key, new_key


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m app.cli", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("migrate", help="upgrade the database to the migration head")
    down = sub.add_parser("downgrade", help="downgrade the database to a revision")
    down.add_argument("revision", help="target revision, e.g. base")
    key = sub.add_parser("create-api-key", help="store a new API key and print it (once)")
    key.add_argument("name", help="who the key is for (recorded in alias history)")
    args = parser.parse_args(argv)
    settings = get_settings()
    if args.command == "migrate":
        migrate.upgrade(settings)
        print(f"database at revision {migrate.head_revision()}")
    elif args.command == "downgrade":
        migrate.downgrade(settings, args.revision)
    else:
        migrate.upgrade(settings)
        secret = new_key()
        with session_scope(settings) as session:
            add_key(session=session, name=args.name, key=secret)
        print(secret)
    return 0


if __name__ == "__main__":
    sys.exit(main())
