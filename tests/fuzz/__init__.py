"""The robustness campaign of issue 14: seeded generators of bad inputs and faults against the real
`msc` console script, and an oracle that judges every run (tests/fuzz/campaign.py runs it,
tests/test_robustness.py runs a bounded subset in CI; docs/reliability.md describes both)."""
