"""Pure core: no asyncio, no sockets, no pymavlink, no clock reads (enforced by a test)."""
