sensors: {
