"""Tables of the learning-rule evidence (docs/learning.md) from sweep outputs (python -m studies.learning_tables)."""
