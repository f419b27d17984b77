"""Scripted demonstrators: a real server's robot driven through its socket like an operator.

`operator` streams synthetic hands over /ws, `moves` turns goals into hand motion, `tasks`
holds one demonstrator per task, `run` records one episode per seed (`xrteach demos`).
"""
