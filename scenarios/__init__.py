"""What we run: named scenarios (data files), the runner and the command line."""
