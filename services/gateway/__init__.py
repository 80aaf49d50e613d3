"""The gateway: REST, live events, metrics and a dashboard over the zenoh contract."""
