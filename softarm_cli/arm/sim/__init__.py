"""arm sim of softarm."""
