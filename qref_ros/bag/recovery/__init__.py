"""Reading past damage and repairing cut or damaged bags."""
