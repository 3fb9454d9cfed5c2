# Standing on the flat board with the full controller (no disturbance).
name: flat_balance
description: "Standing on the flat board under the balance controller"
duration_s: 5.0
seed: 0
