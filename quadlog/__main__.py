"""``python -m quadlog``: the same command line as the ``quadlog`` script."""

from quadlog.cli import main

if __name__ == "__main__":  # pragma: no cover
    main()
