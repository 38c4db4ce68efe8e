"""The decentralised runtime: the world, the aerial robot and each ground robot as its own process,
talking over Zenoh (see docs/runtime.md)."""
