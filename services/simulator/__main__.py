"""``python -m services.simulator``: the composition root is ``app.main``."""

from services.simulator.app import main

raise SystemExit(main())
