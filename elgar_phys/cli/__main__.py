"""`python -m elgar_phys.cli COMMAND ...`: the `elgar-phys` command as a module, which is what
torchrun launches (`torchrun --nproc_per_node=N -m elgar_phys.cli train ...`)."""

import sys

from elgar_phys.cli import main

sys.exit(main())
