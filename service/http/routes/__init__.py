"""HTTP routes: thin functions that validate, call repository/analysis, and shape the reply."""
