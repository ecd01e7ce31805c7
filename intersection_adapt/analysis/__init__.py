"""Reading results: statistics, Monte-Carlo Q-values, the multi-seed study, the paper's claims
as records, and the report that renders them."""
