"""deckland services: each a pure core plus a thin zenoh adapter, run as its own process."""
