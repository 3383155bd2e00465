"""Problem files: the schema, units at the boundary, checks, the SI Problem."""
