"""``python -m flrs_core.studies ...`` = ``flrs-study ...``."""

from .cli import main

raise SystemExit(main())
