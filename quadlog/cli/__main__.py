"""``python -m quadlog.cli``: the same as ``python -m quadlog`` and the ``quadlog`` script."""

from quadlog.cli import main

if __name__ == "__main__":  # pragma: no cover
    main()
