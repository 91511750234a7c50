"""`mus-hil bench`: performance figures, each measured beside its reference in the same run."""
