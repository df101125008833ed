"""Analysis: metrics of results, closed-form error solutions, singularity prediction."""
