"""The policy cache service: registers layouts, builds and serves their tables over zenoh."""
