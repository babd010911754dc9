"""The sub-commands of ``swarmnav``: one module each, with ``add_parser`` and ``run``."""
