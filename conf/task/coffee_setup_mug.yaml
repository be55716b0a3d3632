# CoffeeSetupMug (target): "Pick the mug from the counter and place it under the coffee machine dispenser."
# Success: mug-site xy distance < 0.04, abs(z difference) < 0.10, gripper > 0.25 m from the mug.
_target_: clo.sim.tasks.stove_coffee_tasks.CoffeeSetupMug
name: CoffeeSetupMug
role: target
horizon: 600
