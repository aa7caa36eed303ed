from bdtrack.cli.main import main

raise SystemExit(main())
