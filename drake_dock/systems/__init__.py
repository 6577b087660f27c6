"""Drake LeafSystems, one per file: thin wrappers with named ports around the maths modules."""
