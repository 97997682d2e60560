"""`python -m modelgen` runs the command line."""

from modelgen.cli import main

main()
