"""One module per task; see sim/__init__.py for the registry."""
