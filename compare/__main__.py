"""``python -m compare`` is ``slam-xcheck``."""

from compare.cli import main

raise SystemExit(main())
