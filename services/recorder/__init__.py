"""Mission recorder (MCAP) and log tools."""
