"""vision of softarm."""
