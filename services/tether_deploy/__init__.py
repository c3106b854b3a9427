"""tether-deploy: start a run's services on several machines from one hosts file.

Kept free of imports: ``python -m tether_deploy.remote`` runs on every host for
each action and must start fast.
"""
