dicmap:
  branch_leads_s: [0.5]
