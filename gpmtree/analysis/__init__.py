"""Reference solutions, error measures and plots."""
