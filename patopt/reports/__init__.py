"""Reports: files and plots drawn from a job's results; nothing here computes a response.

``run.plots``, ``mc.plots`` and ``pareto.plot`` are called by the jobs with the data they
computed (the run's response envelope comes from :func:`patopt.jobs.run.envelope_data`).
"""
