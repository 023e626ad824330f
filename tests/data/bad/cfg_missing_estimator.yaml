env:
  estimator: /nonexistent/estimator-dir
