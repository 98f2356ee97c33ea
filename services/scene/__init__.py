"""The scene file: data model (model), goal literals (goal), loading and validation (load), JSON Schema."""
