"""The command line, one module per verb group; ``main`` builds the parser and runs a verb
(``hgrail-bench`` and ``python -m hgrail_bench``).

Each command imports the modules it needs when it runs (imports inside the ``cmd_``
functions): starting the command line imports no torch, SB3 or matplotlib
(``tests/test_startup.py``).
"""
