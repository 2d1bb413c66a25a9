"""viz of softarm."""
