from jaxrl.train import main

raise SystemExit(main())
