"""deckland: automatic landing of a multirotor on a moving ship deck."""

__version__ = "0.1.0"
