"""arm serial of softarm."""
