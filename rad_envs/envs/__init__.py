"""Gymnasium environments of rad_envs (single envs and native vector envs)."""
