"""MLflow runs -> report tables (Markdown, LaTeX) beside the paper's numbers, curves, claims."""
