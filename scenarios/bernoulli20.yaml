# Independent (Bernoulli) loss of 20 % in each direction, no delay: the simplest lossy link.
name: bernoulli20
description: 20 % Bernoulli loss each way, no delay
channel:
  model: bernoulli
  loss: 0.2
