"""The pages: what the report, the claims and the figures write from the records the
experiments left (they run nothing themselves). The report command and its index
(:mod:`.report_cli`), the grid experiments' renderers (:mod:`.figures`), the paper's claims
(:mod:`.claims`, command :mod:`.claims_cli`) and the figures over seeds (:mod:`.seed_figures`,
their plots :mod:`.seed_plots`, the families of folders and the points both draw
:mod:`.families`; command :mod:`.figures_cli`)."""
