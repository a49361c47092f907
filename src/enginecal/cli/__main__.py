"""``python -m enginecal.cli``: the same as the ``enginecal`` console script."""

from enginecal.cli import main

if __name__ == "__main__":
    main()
