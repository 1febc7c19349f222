"""``python -m native.simulate (--regenerate DIR | --verify DIR) [NAME ...]``: see `main`."""

from .project import main

raise SystemExit(main())
