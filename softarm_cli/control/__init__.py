"""control of softarm."""
