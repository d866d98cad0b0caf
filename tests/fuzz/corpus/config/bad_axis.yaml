sensors: [{name: a, position: [0,0,0], axis: [0,0,0], noise_std: -1}]
