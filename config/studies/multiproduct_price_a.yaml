# The chapter's product-A price table (section 3.3): the multi-product plant's economic
# optimum for product-A prices of 600 to 1000 $/t, in 50 $/t steps (the chapter's 600, 700,
# 800, 900, 1000 are among them).
# Run: chem_apc_study run config/studies/multiproduct_price_a.yaml --out study_results
study: sweep
title: "Multi-product plant (3.3): economic optimum against the price of product A"
model: multiproduct
executor: inprocess
sweep:
  parameter: price_A         # $/t
  start: 600.0
  stop: 1000.0
  points: 9
