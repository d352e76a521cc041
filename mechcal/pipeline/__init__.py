"""YAML pipelines: schema, validation and running."""
