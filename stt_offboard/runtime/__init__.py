"""The companion app's asyncio runtime (the thin shell around the pure core)."""
