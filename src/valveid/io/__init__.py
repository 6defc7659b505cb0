"""Reading and writing valveid input files: cam lift tables and measured records."""
