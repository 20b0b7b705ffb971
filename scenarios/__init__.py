"""What we run: the named scenarios and the other data files, the command line that parses, calls
the library and writes files (one run skeleton: staging, figures, specs, exit_codes), and its
commands: solve, compare, gaits, execute, controllability, replay, regression, sweep/, longrange/."""
