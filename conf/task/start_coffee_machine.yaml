# StartCoffeeMachine (excluded in the paper): "Press the button on the coffee machine to serve coffee."
# Excluded in the paper for an evaluation issue. Success: turned_on latch and gripper > 0.15 m from every start button.
_target_: clo.sim.tasks.stove_coffee_tasks.StartCoffeeMachine
name: StartCoffeeMachine
role: excluded
horizon: 300
