"""Built-in mechanisms and the symbolic helper that generates their code."""
