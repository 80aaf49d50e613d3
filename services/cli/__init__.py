"""The ``aislesight`` command line."""
