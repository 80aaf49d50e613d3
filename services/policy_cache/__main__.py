"""``python -m services.policy_cache``: the composition root is ``app.main``."""

from services.policy_cache.app import main

raise SystemExit(main())
