"""``python -m services.tracker``: the composition root is ``app.main``."""

from services.tracker.app import main

raise SystemExit(main())
