# The chapter's feed-price table (section 3.2): the CSTR's economic optimum for feed costs
# of 40 to 70 $/kg, here in 1 $/kg steps (the chapter's 40, 50, 60, 70 are among them).
# Run: chem_apc_study run config/studies/cstr_feed_price.yaml --out study_results
study: sweep
title: "CSTR (3.2): economic optimum against the feed price"
model: cstr_rto
executor: inprocess
sweep:
  parameter: feed_price      # $/kg of A fed
  start: 40.0
  stop: 70.0
  points: 31
