"""The paper's evaluation: its three rounds as campaigns (``rounds``), the fifteen metrics of its
metrics table with confidence intervals (``metrics``), the report's tables and figures (``report``,
``plots``) and the replay of one mission from its records (``replay``). The commands are
``d3arc eval`` and ``d3arc replay``; docs/evaluation.md has the definitions and the readings."""
