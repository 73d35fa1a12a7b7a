from streampi.cli import main

raise SystemExit(main())
