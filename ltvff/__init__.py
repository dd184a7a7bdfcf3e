"""ltvff, the application: command line, scenarios, metrics, figures and recordings."""
