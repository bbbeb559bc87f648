"""Stage 1, text -> Formation: the CLIPSwarm search and what it needs (shapes, drawings, scorers)."""
