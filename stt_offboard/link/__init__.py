"""MAVLink link layer: a sans-IO protocol core and thin asyncio transports."""
