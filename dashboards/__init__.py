"""The live viser dashboard: ``model`` (plain state), ``ui`` (the page), ``node`` (Zenoh wiring),
``traffic`` (synthetic stack traffic), ``browser`` (headless Chromium helpers), ``soak`` (memory /
rate measurement). Run it with ``streampi node dashboard --robot sim``."""
