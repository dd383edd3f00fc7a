from coquad.cli import main

raise SystemExit(main())
