"""``python -m flexctl`` entry point."""

from flexctl.cli.app import main

if __name__ == "__main__":
    main()
