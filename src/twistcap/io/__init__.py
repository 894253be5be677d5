"""Reading and writing results in the formats of other tools."""
