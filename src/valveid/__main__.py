"""``python -m valveid``: the command line (:func:`valveid.cli.main`)."""

from valveid.cli import main

raise SystemExit(main())
