# StartCoffeeMachine (excluded in the paper for an evaluation issue): "Press the button on the coffee
# machine to serve coffee."; success: turned_on latch and gripper > 0.15 m from every start button.
_target_: clo.sim.tasks.stove_coffee_tasks.StartCoffeeMachine
name: StartCoffeeMachine
role: excluded
horizon: 300
