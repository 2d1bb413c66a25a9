"""sessions of softarm."""
