"""`python -m aecom.conformance`."""

from aecom.conformance.cli import main

raise SystemExit(main())
