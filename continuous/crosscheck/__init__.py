"""Known-answer checks of the continuous learners: the TD3 low level against discounted
LQR, the meta-policy against exact optima of a tabular option SMDP."""
