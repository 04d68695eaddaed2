"""``python -m pneumarm``: the same command line as ``pneumarm``."""

from pneumarm.cli import main

raise SystemExit(main())
