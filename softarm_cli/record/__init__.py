"""Event types, topic names and the MCAP writer/reader."""
